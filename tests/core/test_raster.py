"""Rasteriser against analytic geometry: coverage, perspective-correct depth, occlusion."""
import numpy as np
import pytest

from smd_handcap.depth.camera import Intrinsics
from smd_handcap.synth.raster import composite, cylinder_mesh, rasterise, render_depth, render_plane

K = Intrinsics.default(80, 60)


def brute_force(tri_cam, K):
    """Reference coverage (H,W) bool and depth (H,W) m of one triangle (3,3), pixel by pixel."""
    uv = K.project(tri_cam)
    u, v = K.pixel_grid()
    p = np.stack([u, v], -1)

    def cross(a, b, q):
        return (b[0] - a[0]) * (q[..., 1] - a[1]) - (b[1] - a[1]) * (q[..., 0] - a[0])
    e = np.stack([cross(uv[1], uv[2], p), cross(uv[2], uv[0], p), cross(uv[0], uv[1], p)])
    inside = np.all(e >= -1e-9, 0) | np.all(e <= 1e-9, 0)
    n = np.cross(tri_cam[1] - tri_cam[0], tri_cam[2] - tri_cam[0])
    depth = render_plane(K, tri_cam[0], n)
    return inside, depth


def quad(x0, x1, y0, y1, z):
    V = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], float)
    return V, np.array([[0, 1, 2], [0, 2, 3]])


def test_single_triangle_matches_brute_force():
    tri = np.array([[-0.1, -0.08, 0.5], [0.12, -0.02, 0.6], [0.0, 0.1, 0.55]])
    depth = render_depth(tri, [[0, 1, 2]], K)
    inside, ref = brute_force(tri, K)
    assert inside.sum() > 200
    assert np.array_equal(depth > 0, inside)
    assert np.allclose(depth[inside], ref[inside], rtol=1e-5)


def test_axis_aligned_quad_pixel_count_and_depth():
    V, T = quad(-0.1, 0.1, -0.05, 0.05, 0.5)
    depth = render_depth(V, T, K)
    uv = K.project(V)
    cols = np.floor(uv[:, 0].max()) - np.ceil(uv[:, 0].min()) + 1
    rows = np.floor(uv[:, 1].max()) - np.ceil(uv[:, 1].min()) + 1
    assert (depth > 0).sum() == cols * rows
    assert np.all(depth[depth > 0] == np.float32(0.5))


def test_tilted_quad_is_perspective_correct():
    # A strongly slanted plane: affine (non-perspective) interpolation of z would be off by mm.
    V = np.array([[-0.3, -0.2, 0.4], [0.3, -0.2, 1.6], [0.3, 0.2, 1.6], [-0.3, 0.2, 0.4]])
    depth = render_depth(V, [[0, 1, 2], [0, 2, 3]], K)
    plane = render_plane(K, V[0], np.cross(V[1] - V[0], V[3] - V[0]))
    hit = depth > 0
    assert hit.sum() > 1000
    assert np.abs(depth[hit] - plane[hit]).max() < 1e-5


def test_subdivided_quad_has_no_cracks():
    # A jittered grid mesh over the same rectangle covers exactly the same pixels.
    n = 9
    x = np.linspace(-0.1, 0.1, n)
    y = np.linspace(-0.07, 0.07, n)
    X, Y = np.meshgrid(x, y)
    rng = np.random.default_rng(3)
    X[1:-1, 1:-1] += rng.uniform(-0.008, 0.008, (n - 2, n - 2))
    Y[1:-1, 1:-1] += rng.uniform(-0.005, 0.005, (n - 2, n - 2))
    V = np.stack([X.ravel(), Y.ravel(), np.full(n * n, 0.5)], 1)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]
    T = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    Vq, Tq = quad(-0.1, 0.1, -0.07, 0.07, 0.5)
    assert np.array_equal(render_depth(V, T, K) > 0, render_depth(Vq, Tq, K) > 0)


@pytest.mark.parametrize("near_first", [True, False])
def test_occlusion_and_labels(near_first):
    Vn, Tn = quad(-0.05, 0.05, -0.05, 0.05, 0.4)
    Vf, Tf = quad(-0.15, 0.15, -0.1, 0.1, 0.8)
    parts = [(Vn, Tn, 7), (Vf, Tf, 3)] if near_first else [(Vf, Tf, 3), (Vn, Tn, 7)]
    V = np.concatenate([p[0] for p in parts])
    T = np.concatenate([parts[0][1], parts[1][1] + 4])
    labels_in = np.array([parts[0][2]] * 2 + [parts[1][2]] * 2)
    depth, labels = render_depth(V, T, K, tri_label=labels_in)
    assert labels.dtype == np.int32
    centre = (int(round(K.cy)), int(round(K.cx)))
    assert depth[centre] == np.float32(0.4) and labels[centre] == 7
    side = (centre[0], centre[1] + 11)  # outside the near quad (8.7 px), inside the far one
    assert depth[side] == np.float32(0.8) and labels[side] == 3
    assert np.all(labels[depth == 0] == -1) and np.all(labels[depth > 0] >= 0)
    assert set(np.unique(depth)) == {0.0, np.float32(0.4), np.float32(0.8)}
    near_only = render_depth(Vn, Tn, K)
    assert np.array_equal(labels == 7, near_only > 0)


def test_triangles_behind_camera_are_dropped():
    tri_behind = np.array([[-0.1, 0, -0.5], [0.1, 0, -0.5], [0, 0.1, -0.5]])
    tri_straddle = np.array([[-0.1, 0, 0.5], [0.1, 0, 0.5], [0, 0.1, -0.2]])
    for tri in (tri_behind, tri_straddle):
        depth, idx = rasterise(tri, [[0, 1, 2]], K)
        assert not depth.any() and np.all(idx == -1)


def test_partially_off_screen_and_empty():
    tri = np.array([[-1.0, -0.02, 0.5], [0.05, -0.5, 0.5], [0.05, 0.6, 0.5]])
    depth = render_depth(tri, [[0, 1, 2]], K)
    inside, _ = brute_force(tri, K)
    assert np.array_equal(depth > 0, inside)
    assert not render_depth(np.zeros((0, 3)), np.zeros((0, 3), int), K).any()


def test_tri_label_length_checked():
    V, T = quad(-0.1, 0.1, -0.1, 0.1, 0.5)
    with pytest.raises(ValueError, match="tri_label"):
        render_depth(V, T, K, tri_label=[1])


def test_plane_depth_matches_backprojection():
    point, normal = np.array([0.0, 0.1, 0.9]), np.array([0.0, -0.8, -0.6])
    depth = render_plane(K, point, normal)
    assert depth.shape == (60, 80) and depth.dtype == np.float32 and (depth > 0).all()
    pts = K.depth_to_points(depth)
    assert np.abs((pts - point) @ (normal / np.linalg.norm(normal))).max() < 1e-6
    # A plane only visible in the lower half (a table seen from above the camera's axis).
    table = render_plane(K, [0, 0.2, 1.0], [0, 1, 0])
    assert (table[-1] > 0).all() and not table[: int(K.cy) + 1].any()


def test_composite_nearest_non_zero_wins():
    a = np.array([[0.0, 0.5, 0.9], [0.0, 0.0, 0.3]], np.float32)
    b = np.array([[0.7, 0.6, 0.2], [0.0, 0.4, 0.0]], np.float32)
    assert composite(a, b).tolist() == [[np.float32(0.7), 0.5, np.float32(0.2)],
                                        [0.0, np.float32(0.4), np.float32(0.3)]]


def test_cylinder_mesh_closed_outward_volume():
    S = 16
    V, T = cylinder_mesh([0.0, 0.0, 0.5], [0.1, 0.05, 0.7], 0.03, 0.02, segments=S)
    assert V.shape == (2 * S + 2, 3) and T.shape == (4 * S, 3)
    edges = np.sort(np.concatenate([T[:, [0, 1]], T[:, [1, 2]], T[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert np.all(counts == 2)
    directed = np.concatenate([T[:, [0, 1]], T[:, [1, 2]], T[:, [2, 0]]])
    assert len(np.unique(directed, axis=0)) == len(directed)   # consistently wound
    a, b, c = V[T[:, 0]], V[T[:, 1]], V[T[:, 2]]
    volume = np.einsum("ij,ij->", a, np.cross(b, c)) / 6       # > 0 iff normals point out
    h = np.linalg.norm([0.1, 0.05, 0.2])
    A0, A1 = (S / 2 * np.sin(2 * np.pi / S) * r ** 2 for r in (0.03, 0.02))
    assert volume == pytest.approx(h / 3 * (A0 + A1 + np.sqrt(A0 * A1)), rel=1e-9)


def test_cylinder_render_backface_culling_agrees():
    V, T = cylinder_mesh([-0.1, 0.02, 0.6], [0.12, -0.03, 0.65], 0.035, 0.025, segments=24)
    full = render_depth(V, T, K)
    culled = render_depth(V, T, K, cull_backfaces=True)
    assert (full > 0).sum() > 100
    assert np.array_equal(full > 0, culled > 0)
    assert np.allclose(full, culled)
    hit = full > 0
    assert full[hit].min() > 0.5 and full[hit].max() < 0.7
