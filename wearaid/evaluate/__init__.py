"""Evaluation commands: depth against rendered truth, planes (the seed's Table 1), hazards."""
