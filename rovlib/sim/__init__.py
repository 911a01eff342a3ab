"""The simulator: renders what a stereo rig sees, with ground truth for every frame."""
