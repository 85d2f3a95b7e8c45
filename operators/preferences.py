"""Add-on preferences: the tracker's defaults (Edit > Preferences > Add-ons > SMD Hand Capture).

`tracker_settings(context)` turns them into keyword arguments for the core's
`TrackerSettings`, keeping only the fields the core knows.
"""
from __future__ import annotations

import dataclasses

import bpy
from bpy.props import BoolProperty, FloatProperty, IntProperty

from ..smd_handcap.track.settings import TrackerSettings

ADDON = __package__.rpartition(".")[0]      # the extension's root package
CORE = TrackerSettings()                    # the defaults come from the core, never restated


class SMDHAND_AddonPreferences(bpy.types.AddonPreferences):
    bl_idname = ADDON

    points_per_phalanx: IntProperty(
        name="Points per Phalanx", default=CORE.points_per_phalanx, min=1, max=64,
        description="Surface sample points drawn on each finger bone per iteration")
    palm_points: IntProperty(
        name="Palm Points", default=CORE.palm_points, min=1, max=256,
        description="Surface sample points drawn on the palm per iteration")
    iterations: IntProperty(
        name="Iterations per Frame", default=CORE.iterations, min=1, max=5000,
        description="Optimiser iterations spent on each frame")
    mu: FloatProperty(
        name="Meta Step (μ)", default=CORE.mu, min=0.0, soft_max=1.0, precision=3,
        description="SMD meta step size μ, normalised per parameter (Bray et al. 2005 use about 0.09; "
                    "0.03 tracks best in the benchmark)")
    lam: FloatProperty(
        name="Decay (λ)", default=CORE.lam, min=0.0, max=1.0, precision=3,
        description="SMD decay λ of the gain vector, 0 to 1 (paper: close to 1)")
    stochastic: BoolProperty(
        name="Stochastic Sampling", default=CORE.stochastic,
        description="Draw new surface points every iteration (SMD); off: a fixed point set")
    seed: IntProperty(name="Seed", default=CORE.seed, min=0, description="Random seed of the sampling")
    calibrate_digits: IntProperty(
        name="Digit Length Frames", default=CORE.calibrate_digits, min=0, max=1000,
        description="Frames, after the hand size, over which each finger's length is measured "
                    "(0: the rig's proportions as they are)")
    use_filter: BoolProperty(
        name="Smooth Before Bake", default=True,
        description="Smooth the solved motion with the adaptive filter before baking")
    filter_strength: FloatProperty(
        name="Strength", default=0.5, min=0.0, max=1.0, subtype='FACTOR',
        description="How strongly the adaptive filter smooths (0 = raw)")
    tick_seconds: FloatProperty(
        name="UI Time Slice", default=0.1, min=0.01, max=2.0, unit='TIME_ABSOLUTE',
        description="Longest time the interactive Solve works before letting the UI redraw")

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        col = layout.column(heading="Sampling")
        col.prop(self, "points_per_phalanx")
        col.prop(self, "palm_points")
        col.prop(self, "stochastic")
        col.prop(self, "seed")
        col = layout.column(heading="Optimiser")
        col.prop(self, "iterations")
        col.prop(self, "mu")
        col.prop(self, "lam")
        col = layout.column(heading="Calibration")
        col.prop(self, "calibrate_digits")
        col = layout.column(heading="Bake")
        col.prop(self, "use_filter")
        sub = col.row()
        sub.active = self.use_filter
        sub.prop(self, "filter_strength")
        layout.prop(self, "tick_seconds")


def get(context=None) -> SMDHAND_AddonPreferences | None:
    """The preferences, or None when the add-on is not enabled under its root name."""
    context = context or bpy.context
    addon = context.preferences.addons.get(ADDON)
    return addon.preferences if addon else None


DEFAULTS = {k: getattr(CORE, k) for k in ("points_per_phalanx", "palm_points", "iterations", "mu",
                                         "lam", "stochastic", "seed", "calibrate_digits")}


def tracker_kwargs(context=None, **overrides) -> dict:
    """Preference values as TrackerSettings keyword arguments (core field names)."""
    prefs = get(context)
    values = {k: (getattr(prefs, k) if prefs else v) for k, v in DEFAULTS.items()}
    values.update({k: v for k, v in overrides.items() if v is not None})
    return values


def tracker_settings(context=None, **overrides):
    """A core `TrackerSettings` from the preferences (unknown fields are dropped)."""
    known = {f.name for f in dataclasses.fields(TrackerSettings)}
    return TrackerSettings(**{k: v for k, v in tracker_kwargs(context, **overrides).items()
                              if k in known})


classes = (SMDHAND_AddonPreferences,)
