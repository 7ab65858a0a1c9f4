"""wearaid: a head-worn stereo mobility aid that warns of steps, drop-offs and obstacles."""

__version__ = "0.1.0"
