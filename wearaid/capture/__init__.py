"""The eyepiece: stereo cameras and IMUs behind small interfaces, chosen by config."""
