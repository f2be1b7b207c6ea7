"""Optional Capytaine BEM added mass (towjax[bem]); skipped without Capytaine.

Coarse meshes keep the whole file to a few seconds; the resolution studies behind the
tolerances are in the docstrings of the tests.
"""

import dataclasses
from collections import Counter

import numpy as np
import pytest

cpt = pytest.importorskip("capytaine")

from towjax import bem  # noqa: E402
from towjax.hydrodynamics import lamb_k_factors  # noqa: E402
from towjax.presets import paper_vehicle  # noqa: E402
from towjax.water import Water  # noqa: E402

RHO = 1025.0
RES = 12  # paper vehicle: 1226 panels, ~2-3 s; heave within 2 % of the resolution-32 value


@pytest.fixture(scope="module")
def paper_bem():
    vehicle = paper_vehicle()
    return vehicle, bem.added_mass_bem(vehicle, RHO, RES)


@pytest.mark.parametrize("mesher", ["towjax", "capytaine"])
def test_sphere_added_mass(mesher):
    """Translation added mass of a sphere = rho Vol / 2 (resolution 24: within 2 %)."""
    a = 0.6
    if mesher == "towjax":
        body = bem.mesh_spheroid(2 * a, 2 * a, resolution=24)
    else:
        mesh = cpt.mesh_sphere(radius=a, center=(0, 0, 0), resolution=(12, 24))
        body = cpt.FloatingBody(mesh=mesh, dofs=cpt.rigid_body_dofs(rotation_center=(0, 0, 0)))
    A = bem.added_mass_of_body(body, RHO)
    expected = 0.5 * RHO * 4.0 / 3.0 * np.pi * a**3
    np.testing.assert_allclose(np.diag(A)[:3], expected, rtol=0.03)
    assert np.all(np.abs(np.diag(A)[3:]) < 1e-3 * expected * a**2)  # no rotation added mass
    np.testing.assert_allclose(A, A.T, atol=1e-9 * expected)


def test_prolate_spheroid_lamb():
    """L/D = 5: Lamb's k1 = 0.0591 and k2 = 0.894 (resolution 32: -1.2 % and -0.6 %)."""
    length, diameter = 2.5, 0.5
    k1, k2, _ = (float(k) for k in lamb_k_factors(length / diameter))
    A = bem.added_mass_of_body(bem.mesh_spheroid(length, diameter, resolution=32), RHO)
    rho_vol = RHO * np.pi / 6.0 * length * diameter**2
    np.testing.assert_allclose(A[0, 0] / rho_vol, k1, rtol=0.05)
    np.testing.assert_allclose(A[1, 1] / rho_vol, k2, rtol=0.05)
    np.testing.assert_allclose(A[2, 2] / rho_vol, k2, rtol=0.05)


def test_vehicle_mesh_is_closed_and_oriented():
    """Every edge is shared by exactly two panels, once in each direction (watertight,
    consistently oriented); the enclosed volume is the hull's plus the exposed fins'
    NACA sections (0.685 t c^2 per span; resolution 24: -1.3 %, the hull's polygon);
    the mesh is port-starboard symmetric; the vertical fin points up in Capytaine's axes."""
    vehicle = paper_vehicle()
    mesh = bem.mesh_vehicle(vehicle, resolution=24).mesh
    directed = Counter()
    for face in mesh.faces:
        face = [int(v) for v in face]
        face = list(dict.fromkeys(face))  # a triangle may be stored with a repeated vertex
        for a, b in zip(face, face[1:] + face[:1], strict=True):
            directed[(a, b)] += 1
    assert all(n == 1 for n in directed.values())
    assert all(directed.get((b, a)) == 1 for a, b in directed)
    R, L = 0.5 * vehicle.hull_diameter, vehicle.hull_length
    exposed = {"main_wing": 2.3 - 2 * R, "tail_wing": 1.6 - 2 * R, "vertical_tail": 1.4}
    fins = sum(0.685 * f.thickness_ratio * f.chord**2 * exposed[f.name] for f in vehicle.fins)
    np.testing.assert_allclose(mesh.volume, np.pi * R**2 * L + fins, rtol=0.02)
    centres = mesh.faces_centers
    mirrored = np.sort(np.round(centres * [1.0, -1.0, 1.0], 9).view("f8,f8,f8"), axis=0)
    np.testing.assert_array_equal(mirrored, np.sort(np.round(centres, 9).view("f8,f8,f8"),
                                                    axis=0))
    z = mesh.vertices[:, 2]
    np.testing.assert_allclose([z.max(), z.min()], [R + 1.4, -R], atol=0.01)


def test_paper_vehicle_bem_vs_strip(paper_bem):
    """Symmetric positive definite; the heave term within 30 % of strip theory (found:
    -7 % at resolution 12, -9 % at 32); the couplings have strip theory's signs, and the
    vertical tail on top gives sway-roll > 0 (a check of the axis conversion)."""
    vehicle, A = paper_bem
    assert A.shape == (6, 6)
    np.testing.assert_allclose(A, A.T)
    assert np.all(np.linalg.eigvalsh(A) > 0.0)
    strip = np.asarray(vehicle.strip_theory_added_mass(Water(RHO, 9.81)))
    assert abs(A[2, 2] / strip[2, 2] - 1.0) < 0.30
    assert abs(A[1, 1] / strip[1, 1] - 1.0) < 0.30
    assert A[2, 4] < 0.0 and strip[2, 4] < 0.0  # main wing ahead of the origin
    assert A[1, 5] < 0.0 and strip[1, 5] < 0.0  # vertical tail behind it
    assert A[1, 3] > 0.0  # fin above the axis: local sway v - z p with z < 0
    # port-starboard symmetry: longitudinal (surge, heave, pitch) and lateral (sway,
    # roll, yaw) motions do not couple
    lon, lat = [0, 2, 4], [1, 3, 5]
    assert np.max(np.abs(A[np.ix_(lon, lat)])) < 1e-4 * np.max(np.abs(A))


def test_compare_cache_and_vehicle_use(paper_bem, tmp_path):
    vehicle, A = paper_bem
    out = bem.compare_with_strip_theory(vehicle, Water(RHO, 9.81), RES, bem=A)
    assert set(out) >= {"bem", "strip", "diagonal_relative_difference"}
    rel = out["diagonal_relative_difference"]
    np.testing.assert_allclose(rel, np.diag(A) / np.diag(out["strip"]) - 1.0)
    assert "M_heave" in bem.format_comparison(out)

    path = tmp_path / "am.npz"
    bem.cache_added_mass(vehicle, path, RHO, RES, matrix=A)
    loaded, meta = bem.load_added_mass(path, return_metadata=True)
    np.testing.assert_array_equal(loaded, A)
    assert meta["capytaine_version"] == cpt.__version__
    assert meta["resolution"] == RES and meta["hull_diameter"] == pytest.approx(0.4)
    assert [f["name"] for f in meta["fins"]] == [f.name for f in vehicle.fins]

    v2 = dataclasses.replace(vehicle, added_mass=bem.load_added_mass(path))
    np.testing.assert_allclose(np.asarray(v2.added_mass_matrix(Water())), A)


def test_bem_command_writes_cache(tmp_path, capsys):
    from towjax.cli import main

    path = tmp_path / "paper.npz"
    assert main(["bem", "--out", str(path), "--resolution", "8"]) == 0
    assert "M_heave" in capsys.readouterr().out
    assert bem.load_added_mass(path).shape == (6, 6)


def test_mesh_errors():
    vehicle = paper_vehicle()
    with pytest.raises(NotImplementedError):
        bem.mesh_vehicle(dataclasses.replace(vehicle, hull_profile="spheroid"))
    thick = dataclasses.replace(vehicle.fins[0], thickness_ratio=0.7)
    with pytest.raises(ValueError):
        bem.mesh_vehicle(dataclasses.replace(vehicle, fins=(thick,)))
