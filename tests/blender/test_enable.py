def test_extension_enables_from_checkout(ext):
    import bpy
    assert ext.__name__ in bpy.context.preferences.addons
    assert hasattr(ext, "operators")


def test_preferences_start_from_the_core_defaults(ext):
    """The add-on's preferences restate no tuned value: a fresh install solves with the
    core's TrackerSettings (it once solved with 40 iterations while the core had moved to 38)."""
    import dataclasses

    import bpy
    prefs = bpy.context.preferences.addons[ext.__name__].preferences
    core = ext.smd_handcap.track.settings.TrackerSettings()
    settings = ext.operators.preferences.tracker_settings(bpy.context)
    for field in ("points_per_phalanx", "palm_points", "iterations", "stochastic", "seed",
                  "calibrate_digits"):
        assert getattr(prefs, field) == getattr(core, field), field
    assert abs(prefs.mu - core.mu) < 1e-6 and abs(prefs.lam - core.lam) < 1e-6
    core_fields = dataclasses.asdict(core)
    assert {k: v for k, v in dataclasses.asdict(settings).items() if k not in ("mu", "lam")} == \
        {k: v for k, v in core_fields.items() if k not in ("mu", "lam")}
    prefs.calibrate_digits = 0
    try:
        assert ext.operators.preferences.tracker_settings(bpy.context).calibrate_digits == 0
    finally:
        prefs.calibrate_digits = core.calibrate_digits
