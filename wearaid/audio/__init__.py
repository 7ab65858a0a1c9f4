"""Audio sinks: simpleaudio (the real device), wav (recorded) and null."""
