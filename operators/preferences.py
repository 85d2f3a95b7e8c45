"""Add-on preferences: the tracker's defaults (Edit > Preferences > Add-ons > SMD Hand Capture).

Each preference is one core setting (`FIELDS`: its name in `TrackerSettings.changed`), its
default read from the core; `tracker_settings(context)` is the core's settings with them.
"""
from __future__ import annotations

import bpy
from bpy.props import BoolProperty, FloatProperty, IntProperty

from ..smd_handcap.track.settings import TrackerSettings

ADDON = __package__.rpartition(".")[0]      # the extension's root package
CORE = TrackerSettings()                    # the defaults come from the core, never restated


class SMDHAND_AddonPreferences(bpy.types.AddonPreferences):
    bl_idname = ADDON

    points_per_phalanx: IntProperty(
        name="Points per Phalanx", default=CORE.sampling.points_per_phalanx, min=1, max=64,
        description="Surface sample points drawn on each finger bone per iteration")
    palm_points: IntProperty(
        name="Palm Points", default=CORE.sampling.palm_points, min=1, max=256,
        description="Surface sample points drawn on the palm per iteration")
    iterations: IntProperty(
        name="Iterations per Frame", default=CORE.solve.iterations, min=1, max=5000,
        description="Optimiser iterations spent on each frame")
    mu: FloatProperty(
        name="Meta Step (μ)", default=CORE.solve.mu, min=0.0, soft_max=1.0, precision=3,
        description="SMD meta step size μ, normalised per parameter (Bray et al. 2005 use about 0.09; "
                    "0.03 tracks best in the benchmark)")
    lam: FloatProperty(
        name="Decay (λ)", default=CORE.solve.lam, min=0.0, max=1.0, precision=3,
        description="SMD decay λ of the gain vector, 0 to 1 (paper: close to 1)")
    stochastic: BoolProperty(
        name="Stochastic Sampling", default=CORE.sampling.stochastic,
        description="Draw new surface points every iteration (SMD); off: a fixed point set")
    seed: IntProperty(name="Seed", default=CORE.seed, min=0, description="Random seed of the sampling")
    calibrate_digits: IntProperty(
        name="Digit Length Frames", default=CORE.calibration.digit_frames, min=0, max=1000,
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


# preference -> core setting (TrackerSettings.changed's names)
FIELDS = {"points_per_phalanx": "sampling__points_per_phalanx", "palm_points": "sampling__palm_points",
          "iterations": "solve__iterations", "mu": "solve__mu", "lam": "solve__lam",
          "stochastic": "sampling__stochastic", "seed": "seed", "calibrate_digits": "calibration__digit_frames"}


def tracker_settings(context=None, **overrides):
    """The core's `TrackerSettings` with the preferences' values (`overrides`: preference
    names, None = the preference's own)."""
    prefs = get(context)
    values = {pref: getattr(prefs, pref) if prefs else CORE.get(key) for pref, key in FIELDS.items()}
    values.update({k: v for k, v in overrides.items() if v is not None})
    return CORE.changed(**{FIELDS[k]: v for k, v in values.items()})


classes = (SMDHAND_AddonPreferences,)
