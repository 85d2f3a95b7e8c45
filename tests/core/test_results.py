"""results.py: round trip, atomic writes, validation errors that name the file, ResultWriter."""
import json

import numpy as np
import pytest

from smd_handcap.io.results import ResultError, ResultWriter, load_result, save_result
from smd_handcap.model import dofs
from smd_handcap.track.tracker import FrameResult


def _results(n=4, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        lost = i == 2
        out.append(FrameResult(params=rng.normal(size=26), keypoints=rng.normal(size=(21, 3)),
                               lost=lost, seconds=0.01 * (i + 1), iterations=0 if lost else 10 + i,
                               residual_mm=float("nan") if lost else 2.0 + i, scale=1.0 + 0.01 * i,
                               error="000002.png: no depth" if lost else None))
    return out


def test_round_trip_from_frame_results(tmp_path):
    rs = _results()
    path = tmp_path / "take.result"          # no .npz suffix: numpy must not append one
    assert save_result(path, rs, meta={"take": "x", "n": 4}) == path
    assert [p.name for p in tmp_path.iterdir()] == ["take.result"]
    r = load_result(path)
    np.testing.assert_array_equal(r["keypoints"], np.array([x.keypoints for x in rs]))
    np.testing.assert_array_equal(r["params"], np.array([x.params for x in rs]))
    assert r["keypoints"].shape == (4, 21, 3) and r["params"].shape == (4, 26)
    assert r["lost"].dtype == bool and r["lost"].tolist() == [False, False, True, False]
    np.testing.assert_allclose(r["seconds"], [0.01, 0.02, 0.03, 0.04])
    assert r["iterations"].tolist() == [10, 11, 0, 13]
    assert np.isnan(r["residual_mm"][2]) and r["residual_mm"][3] == 5.0
    np.testing.assert_allclose(r["scale"], [1.0, 1.01, 1.02, 1.03])
    assert r["errors"].tolist() == ["", "", "000002.png: no depth", ""]
    assert r["frames"].tolist() == [0, 1, 2, 3]
    assert tuple(r["param_names"].tolist()) == dofs.PARAM_NAMES
    assert r["meta"] == {"take": "x", "n": 4}
    # the raw file holds the documented keys, readable without pickle
    with np.load(path, allow_pickle=False) as z:
        assert {"keypoints", "params", "lost", "seconds", "iterations", "residual_mm", "scale",
                "errors", "frames", "param_names", "meta"} <= set(z.files)
        assert json.loads(str(z["meta"])) == {"take": "x", "n": 4}


def test_arrays_as_keywords_like_the_blender_side(tmp_path):
    # operators/solve.py calls save_result(tmp, keypoints=, params=, lost=, seconds=)
    kp, pa = np.zeros((3, 21, 3)), np.ones((3, 26))
    path = tmp_path / ".r.tmp1.npz"
    save_result(path, keypoints=kp, params=pa, lost=[0, 1, 0], seconds=[0.1, 0.2, 0.3])
    r = load_result(path)
    assert r["lost"].tolist() == [False, True, False]
    assert r["errors"].tolist() == ["", "", ""] and np.isnan(r["residual_mm"]).all()
    assert r["meta"] == {}


def test_empty_result_round_trips(tmp_path):
    save_result(tmp_path / "e.npz", [])
    r = load_result(tmp_path / "e.npz")
    assert r["keypoints"].shape == (0, 21, 3) and r["params"].shape == (0, 26)


def test_failed_write_leaves_old_file_and_no_temp(tmp_path):
    path = tmp_path / "r.npz"
    save_result(path, _results(2))
    before = path.read_bytes()
    with pytest.raises(ResultError, match="meta"):
        save_result(path, _results(3), meta={"bad": object()})
    with pytest.raises(ResultError, match="lost"):
        save_result(path, keypoints=np.zeros((3, 21, 3)), params=np.zeros((3, 26)),
                    lost=[0, 0], seconds=[0, 0, 0])
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["r.npz"]
    save_result(path, _results(3))                   # overwriting a result works
    assert len(load_result(path)["lost"]) == 3
    assert [p.name for p in tmp_path.iterdir()] == ["r.npz"]


def _write_raw(path, **arrays):
    with open(path, "wb") as f:
        np.savez(f, **arrays)
    return path


def test_load_errors_name_the_file(tmp_path):
    kp, pa, lost, sec = np.zeros((3, 21, 3)), np.zeros((3, 26)), np.zeros(3, bool), np.zeros(3)
    p = _write_raw(tmp_path / "nop.npz", keypoints=kp, lost=lost, seconds=sec)
    with pytest.raises(ResultError, match=r"nop\.npz.*params"):
        load_result(p)
    p = _write_raw(tmp_path / "short.npz", keypoints=kp, params=pa, lost=lost[:2], seconds=sec)
    with pytest.raises(ResultError, match=r"short\.npz.*lost.*\(2,\).*\(3,\)"):
        load_result(p)
    p = _write_raw(tmp_path / "kp.npz", keypoints=np.zeros((3, 20, 3)), params=pa, lost=lost, seconds=sec)
    with pytest.raises(ResultError, match=r"kp\.npz.*\(F,21,3\)"):
        load_result(p)
    p = _write_raw(tmp_path / "order.npz", keypoints=kp, params=pa, lost=lost, seconds=sec,
                   param_names=np.array(dofs.PARAM_NAMES[::-1]))
    with pytest.raises(ResultError, match=r"order\.npz.*param_names"):
        load_result(p)
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip file at all")
    with pytest.raises(ResultError, match=r"junk\.npz"):
        load_result(junk)
    with pytest.raises(FileNotFoundError, match=r"absent\.npz"):
        load_result(tmp_path / "absent.npz")


def test_writer_streams_and_keeps_work_after_an_exception(tmp_path):
    rs = _results(5)
    with ResultWriter(tmp_path / "w.npz", meta={"a": 1}) as w:
        for i, r in enumerate(rs):
            w.append(r, frame=10 + i)
        assert not (tmp_path / "w.npz").exists()      # written on close only
    r = load_result(tmp_path / "w.npz")
    assert r["frames"].tolist() == [10, 11, 12, 13, 14]
    assert r["meta"] == {"a": 1, "complete": True}

    with pytest.raises(KeyboardInterrupt):
        with ResultWriter(tmp_path / "part.npz") as w:
            w.append(rs[0])
            w.append(rs[1])
            raise KeyboardInterrupt
    r = load_result(tmp_path / "part.npz")
    assert len(r["lost"]) == 2 and r["meta"]["complete"] is False

    with pytest.raises(RuntimeError):
        with ResultWriter(tmp_path / "none.npz"):
            raise RuntimeError("before any frame")
    assert not (tmp_path / "none.npz").exists()
    with pytest.raises(ResultError, match="closed"):
        w.append(rs[0])


def test_a_truncated_zip_is_a_result_error_naming_the_file(tmp_path):
    """A result file cut off after a zip's first bytes: ResultError, not zipfile's own error."""
    from smd_handcap.io.results import ResultError, load_result
    bad = tmp_path / "cut.npz"
    bad.write_bytes(b"PK\x03\x04")
    with pytest.raises(ResultError, match="cut.npz"):
        load_result(bad)
