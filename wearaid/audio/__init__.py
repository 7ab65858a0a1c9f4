"""Audio sinks: simpleaudio (the real device), wav (recorded) and null."""

from wearaid.audio.base import AudioSink, Voice
from wearaid.audio.registry import AUDIO_BACKENDS, open_audio_sink

__all__ = ["AUDIO_BACKENDS", "AudioSink", "Voice", "open_audio_sink"]
