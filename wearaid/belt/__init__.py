"""The haptic belt from wearaid's side: hazards to motor patterns over firmware_bridge."""
