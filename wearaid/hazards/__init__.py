"""The hazard-interpretation layer: planes to steps, stairs, drop-offs and obstacles."""
