"""smd_handcap's core (no bpy): a hand tracked through a depth take by stochastic meta-descent.

    from smd_handcap import Take, default_hand, TrackerSettings, TakeSolve
    take = Take.open("TAKE")
    results = TakeSolve(take, default_hand(), TrackerSettings()).run()     # both ways

The public names below load their module on first use (importing the package stays cheap).
Layers: model/ (the hand), depth/ (camera, segmentation, observation), io/ (takes, results),
fit/ (objective, terms, polish, calibration), track/ (tracker, settings, the solve),
synth/ (synthetic takes), eval/ (metrics).
"""
from importlib import import_module

_PUBLIC = {
    "HandModel": "model.hand_model", "ModelError": "model.hand_model", "default_hand": "model.default_hand",
    "Intrinsics": "depth.camera", "IntrinsicsError": "depth.camera",
    "Take": "io.take", "TakeError": "io.take", "FrameError": "io.take",
    "load_result": "io.results", "save_result": "io.results", "ResultError": "io.results",
    "Tracker": "track.tracker", "TrackerSettings": "track.settings", "FrameResult": "track.settings",
    "ObjectiveSettings": "fit.settings", "SamplingSettings": "fit.settings",
    "TakeSolve": "track.session", "track_take": "track.session", "track_take_both_ways": "track.session",
    "adaptive_filter": "track.filter", "synth_take": "synth", "score": "eval.metrics",
}
__all__ = sorted(_PUBLIC)


def __getattr__(name: str):
    if name in _PUBLIC:
        value = getattr(import_module(f".{_PUBLIC[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
