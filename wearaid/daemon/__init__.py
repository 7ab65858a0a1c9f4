"""The daemon: the composition root that wires capture, vision, cues and the belt together."""
