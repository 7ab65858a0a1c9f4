"""Stereo depth: rectification, semi-global matching, reprojection to an organized cloud."""
