"""The vehicle's inertia check on plain floats (no numpy at start): the eigenvalues of the
symmetric 3x3 inertia match LAPACK's (``numpy.linalg.eigvalsh``), and a matrix that is not a
finite 3x3 one is refused with the vehicle file's message rather than a crash."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from airframe.vehicle import VehicleError, load_vehicle, symmetric_eigenvalues


def _random_inertias(n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(15)
    out = []
    for i in range(n):
        rot, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        moments = rng.uniform(1e-5, 1.0, 3) * 10.0 ** rng.uniform(-4, 2)
        if i % 3 == 1:
            moments[1] = moments[0]  # a symmetric quadrotor: two equal principal moments
        if i % 3 == 2:
            moments[:] = moments[0]  # a sphere
        out.append(rot @ np.diag(moments) @ rot.T)
    return out


def test_eigenvalues_match_lapack() -> None:
    for j in _random_inertias(600):
        expected = np.linalg.eigvalsh(j)
        got = symmetric_eigenvalues(j.tolist())
        assert got == pytest.approx(expected, rel=0.0, abs=1e-13 * float(np.abs(expected).max()))
        assert list(got) == sorted(got)


def test_diagonal_and_indefinite() -> None:
    assert symmetric_eigenvalues([[3.0, 0, 0], [0, 1.0, 0], [0, 0, 2.0]]) == (1.0, 2.0, 3.0)
    low, _, high = symmetric_eigenvalues([[0.0, 1.0, 0], [1.0, 0.0, 0], [0, 0, 0.5]])
    assert (low, high) == pytest.approx((-1.0, 1.0), abs=1e-15)


@pytest.mark.parametrize("inertia, message", [
    (((1e-2, 0, 0), (0, 1e-2, 0)), "finite 3x3"),
    (((1e-2, 0, 0), (0, 1e-2, 0), (0, 0)), "finite 3x3"),
    (((1e-2, 0, 0), (0, 1e-2, 0), (0, 0, float("nan"))), "finite 3x3"),
    (((1e-2, 0, 0), (0, 1e-2, 0), (0, 0, "heavy")), "finite 3x3"),
    (None, "finite 3x3"),
    (((1e-2, 1e-3, 0), (0, 1e-2, 0), (0, 0, 1e-2)), "symmetric"),
    (((1e-2, 0, 0), (0, -1e-2, 0), (0, 0, 1e-2)), "positive definite"),
    (((1e-2, 0, 0), (0, 1e-2, 0), (0, 0, 3e-2)), "triangle inequality"),
])
def test_bad_inertia_is_refused(inertia: object, message: str) -> None:
    with pytest.raises(VehicleError, match=message):
        dataclasses.replace(load_vehicle(), inertia_kg_m2=inertia)


def test_numpy_array_and_flat_plate_are_accepted() -> None:
    vehicle = load_vehicle()
    j = np.array(vehicle.inertia_kg_m2)
    assert dataclasses.replace(vehicle, inertia_kg_m2=j).inertia_kg_m2 is j
    plate = ((1e-2, 0.0, 0.0), (0.0, 2e-2, 0.0), (0.0, 0.0, 3e-2))  # Izz = Ixx + Iyy
    assert dataclasses.replace(vehicle, inertia_kg_m2=plate).inertia_kg_m2 == plate


def test_eigenvalues_at_extreme_scales_match_numpy() -> None:
    # Scaled before the sweeps: no overflow of the squares for huge entries, no underflow
    # that would stop the sweeps at once for tiny ones.
    for m in ([[1e160, 0.0, 0.0], [0.0, 2e160, 3e159], [0.0, 3e159, 1e160]],
              [[1e-170, 1e-165, 0.0], [1e-165, 1e-170, 0.0], [0.0, 0.0, 1e-170]]):
        got = symmetric_eigenvalues(m)
        want = np.linalg.eigvalsh(np.array(m))
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * max(map(abs, want)))
    assert symmetric_eigenvalues([[0.0] * 3] * 3) == (0.0, 0.0, 0.0)
