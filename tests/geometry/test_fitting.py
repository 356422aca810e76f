"""Local normals and algebraic circle / sphere fits."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from lmdrepair.geometry.fitting import fit_circle, fit_sphere, local_normals, robust_fit

finite = st.floats(-500, 500, allow_nan=False)


@settings(max_examples=40, deadline=None)
@given(cx=finite, cy=finite, r=st.floats(1, 1000), start=st.floats(0, 6), span=st.floats(0.5, 6.28))
def test_circle_through_exact_points(cx, cy, r, start, span):
    t = np.linspace(start, start + span, 40)
    centre, radius = fit_circle(np.column_stack([cx + r * np.cos(t), cy + r * np.sin(t)]))
    tol = 1e-6 * max(r, abs(cx), abs(cy), 1)
    assert np.allclose(centre, (cx, cy), atol=tol * 100) and abs(radius - r) < tol * 100


def test_sphere_through_exact_points():
    rng = np.random.default_rng(0)
    d = rng.normal(size=(200, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    centre, radius = fit_sphere(np.array([10.0, -20.0, 5.0]) + 80.0 * d)
    assert np.allclose(centre, (10, -20, 5), atol=1e-9) and abs(radius - 80) < 1e-9


def test_robust_fit_ignores_a_dent():
    t = np.linspace(0, 2 * np.pi, 360, endpoint=False)
    r = np.full_like(t, 50.0)
    r[(t > 1.0) & (t < 2.0)] -= 6.0  # a deep flat on one side: pulls a plain fit ~1 mm off centre
    xy = np.column_stack([r * np.cos(t), r * np.sin(t)])
    plain, _ = fit_circle(xy)
    centre, radius, keep = robust_fit(xy, fit_circle)
    assert np.linalg.norm(plain) > 0.5
    assert np.linalg.norm(centre) < 1e-9 and abs(radius - 50) < 1e-9
    assert not keep[(t > 1.05) & (t < 1.95)].any()


def test_local_normals_of_a_plane_and_a_line():
    g = np.stack(np.meshgrid(np.arange(10.0), np.arange(10.0)), -1).reshape(-1, 2)
    tilt = np.radians(30)
    plane = np.column_stack([g[:, 0], g[:, 1] * np.cos(tilt), g[:, 1] * np.sin(tilt)])
    n, ok = local_normals(plane, plane[::7])
    assert ok.all()
    assert np.allclose(np.abs(n @ (0, -np.sin(tilt), np.cos(tilt))), 1, atol=1e-9)
    line = np.column_stack([np.arange(30.0), np.zeros(30), np.zeros(30)])
    _, ok = local_normals(line, line)
    assert not ok.any()  # a single scan line has no normal
