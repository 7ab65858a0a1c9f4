"""The belt's wire protocol, its host link and an emulator of the belt firmware."""
