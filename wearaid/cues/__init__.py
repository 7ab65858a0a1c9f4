"""Spatialized audio cues: the cue policy, the earcon bank and its profiles."""
