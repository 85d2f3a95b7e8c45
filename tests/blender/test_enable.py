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
    prefs_module = ext.operators.preferences
    for pref, key in prefs_module.FIELDS.items():
        if pref not in ("mu", "lam"):
            assert getattr(prefs, pref) == core.get(key), pref
    assert abs(prefs.mu - core.solve.mu) < 1e-6 and abs(prefs.lam - core.solve.lam) < 1e-6
    fields = dataclasses.asdict(settings)
    for name in ("mu", "lam"):              # float32 in Blender's properties
        assert abs(fields["solve"].pop(name) - getattr(core.solve, name)) < 1e-6
    expected = dataclasses.asdict(core)
    expected["solve"].pop("mu"), expected["solve"].pop("lam")
    assert fields == expected
    prefs.calibrate_digits = 0
    try:
        assert prefs_module.tracker_settings(bpy.context).calibration.digit_frames == 0
    finally:
        prefs.calibrate_digits = core.calibration.digit_frames
