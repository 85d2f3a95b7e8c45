"""Synthetic takes with ground truth: motions, the depth renderer and the sensor model."""
from .takes import MOTIONS, MOTIONS_VERSION, motion_params, render_frame, synth_take

__all__ = ["MOTIONS", "MOTIONS_VERSION", "motion_params", "render_frame", "synth_take"]
