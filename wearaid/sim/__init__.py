"""The simulated eyepiece: scenarios rendered by ray casting into stereo pairs with truth."""
