"""Probes with a sensor face: quadrature points, area average, layout column, the wire."""

import math

import numpy as np
import pytest

from dataclasses import replace

from services.publisher import StreamOptions, meta_message
from services.verify import run_meta
from services.wire import models
from solver.case import build_case
from solver.geometry import sensor_points
from solver.layout import LayoutError, read_layout
from tests.services import synthetic
from tests.solver.helpers import run_steps


@pytest.mark.parametrize("dims", [2, 3])
def test_sensor_points_lie_on_the_face_and_integrate_polynomials(dims):
    c = np.array([[0.3, 1.0, 0.2]])
    n = np.array([[0.0, -1.0, 0.0]])
    size = 0.009
    pts, owner, w = sensor_points(c, n, np.array([size]), dims)
    assert np.all(owner == 0) and w.sum() == pytest.approx(1.0)
    assert np.allclose((pts - c) @ n[0], 0.0)  # in the wall plane
    r = np.linalg.norm(pts - c, axis=1)
    assert r.max() <= 0.5 * size + 1e-15
    # the mean of s^2 over the face: L^2/12 on a segment, R^2/4 on a disk (s along the wall)
    s2 = np.sum(w * r**2)
    assert s2 == pytest.approx(size**2 / 12 if dims == 2 else (0.5 * size) ** 2 / 2, rel=1e-12)
    pts0, _, w0 = sensor_points(c, n, np.array([0.0]), dims)
    assert np.array_equal(pts0, c) and list(w0) == [1.0]


def test_a_sized_probe_averages_the_hydrostatic_pressure_over_its_face():
    """A side-wall sensor 0.1 m long centred 0.25 m under the surface of a still tank reads
    the mean of rho g (H - z) over its face, i.e. its centre value (linear field), within 3%;
    its value differs from a point probe's only by the interpolation noise (< 1%)."""
    case = build_case({"dims": 2, "fluid": {"c0": 25.0}, "tank": {"breadth": 1.0, "height": 0.8},
                       "water": {"H": 0.5}, "resolution": {"H_over_dr": 25}, "time": {"t_end": 0.5},
                       "probes": [{"name": "face", "position": [0.0, 0.25], "normal": [1.0, 0.0], "size": 0.1},
                                  {"name": "point", "position": [0.0, 0.25], "normal": [1.0, 0.0]}]})
    sim = run_steps(case)
    face, point = sim.probe_pressures()
    assert face == pytest.approx(1000 * 9.81 * 0.25, rel=0.03)
    assert face == pytest.approx(point, rel=0.01)


def test_layout_size_column_is_read_and_scaled(tmp_path):
    f = tmp_path / "p.csv"
    f.write_text("# scale = ship\nname,x,y,z,nx,ny,nz,size\nA,0,0,1,0,1,0,0.45\n")
    _, probes = read_layout(f)
    assert probes[0]["size"] == 0.45
    case = build_case({"dims": 3, "tank": {"breadth": 1.0, "height": 1.0, "length": 1.0},
                       "probe_layout": {"path": str(f), "scale": "ship"}, "output": {"report_scale": 50.0}})
    assert case.probes[0].size == pytest.approx(0.45 / 50)
    f.write_text("name,x,y,z,nx,ny,nz,size\nA,0,0,1,0,1,0,-1\n")
    with pytest.raises(LayoutError, match="negative size"):
        read_layout(f)


def test_probe_info_carries_the_size_and_reads_wire_1_0_without_it():
    p = models.ProbeInfo(name="P1", position=(0.0, 3.22, 0.16), normal=(0.0, -1.0, 0.0), size=0.009)
    assert models.ProbeInfo.decode(p.encode()) == p
    old = models.ProbeInfo.decode(b'{"name": "P1", "position": [0, 3.22, 0.16], "normal": [0, -1, 0]}')
    assert old.size == 0.0 and math.isfinite(old.size)


def test_sensor_sizes_survive_the_wire_and_the_export():
    """RunMeta -> the meta message -> the RunMeta that `slosh mcap export` writes probes.h5 from."""
    meta = synthetic.meta()
    sizes = np.linspace(0.0, 0.009, len(meta.probe_names))
    msg = meta_message(replace(meta, probe_sizes=sizes), "j", StreamOptions(job="j"))
    assert [p.size for p in msg.probes] == pytest.approx(sizes.tolist())
    assert np.array_equal(run_meta(models.Meta.decode(msg.encode())).probe_sizes, sizes)


def _restricted(start, lst, keep):
    """The CSR neighbour list (start, lst) with only the neighbours in the mask ``keep``."""
    rows = np.repeat(np.arange(len(start) - 1), np.diff(start))
    m = keep[lst]
    new = np.zeros_like(start)
    np.cumsum(np.bincount(rows[m], minlength=len(start) - 1), out=new[1:])
    return new, np.ascontiguousarray(lst[m])


@pytest.mark.parametrize("wall", sorted(__import__("solver.names", fromlist=["WALL_MODELS"]).WALL_MODELS))
def test_wall_load_probes_add_up_to_the_force_the_wall_applies(wall):
    """Point probes at every boundary column of the downstream wall during the dam-break impact,
    summed times dr, equal the normal force that wall's boundary particles and its repulsion put
    on the fluid (wall_forces and wall_repulsion with the other walls taken out), within 1e-9
    relative: the probe reads what the wall applies, column by column."""
    from solver import physics
    from solver.validation import dam_break as db
    from solver.simulation import Simulation

    base = db.buchner_case(10, t_star_end=3.6, scheme={"wall": wall})  # the first-order wall arrives late
    sim = Simulation(base)
    dr = base.dr
    right = np.nonzero(np.abs(sim.wall_nrm @ np.array([0.0, -1.0, 0.0]) - 1) < 1e-12)[0]
    zc = np.unique(np.round(sim.wall_pos[right, 2], 12))
    zc = zc[(zc > 0) & (zc < base.tank.height)]
    case = build_case({**base.resolved_dict(), "probes": [
        {"name": f"c{k}", "position": [3.22, float(z)], "normal": [-1.0, 0.0]} for k, z in enumerate(zc)]})
    sim = Simulation(case)
    sim.advance_to(case.time.t_end)
    probes = sim.probe_pressures()
    assert probes.max() > 0.3 * 1000 * 9.81 * 0.6  # the impact is on
    # the same force from the wall model: the pairs with the columns' boundary particles only
    cols = np.zeros(len(sim.wall_pos), dtype=bool)
    cols[right] = True
    cols &= (sim.wall_pos[:, 2] > 0) & (sim.wall_pos[:, 2] < case.tank.height)
    s, lst = _restricted(sim.fw_start, sim.fw_list, cols)
    sim.pressures()
    n = sim.n
    dudt, dvdt = np.zeros((n, 3)), np.zeros(n)
    physics.wall_forces(sim.p.pos, sim.p.vel, sim.p.vol, sim.rho[:n], sim.pres[:n], sim.gradp, sim.gradu, sim.wall_pos,
                        sim.wall_nrm, sim.wall_off, sim.wall_vol, s, s[1:], lst, sim.prm, sim.frame(sim.t), dudt, dvdt)
    physics.wall_repulsion(sim.p.pos, np.array([[0.0, -1.0, 0.0]]), np.array([-3.22]), *sim.repulsion, dudt)
    force = -float(np.sum(sim.p.mass * dudt[:, 1]))  # on the wall, along its outward normal +y [N/m]
    assert force > 0
    # each column's reading is calibrated by its reading in a uniform pressure (1 away from corners)
    assert float(np.sum(probes * sim.load_map.unit) * dr) == pytest.approx(force, rel=1e-9)
    assert sim.load_map.unit[0] == pytest.approx(0.68, abs=0.01) and np.allclose(sim.load_map.unit[3:-3], 0.9992, atol=1e-4)


def test_the_probe_reading_travels_with_the_data(tmp_path):
    """The case's output.probe_reading reaches the wire meta and probes.h5; a meta of wire 1.1
    (without the field) decodes as the reading it had, "shepard"."""
    import h5py

    from solver.sink import HDF5Sink

    meta = synthetic.meta()
    assert meta.case["output"]["probe_reading"] == "wall-load"
    msg = models.Meta.decode(meta_message(meta, "j", StreamOptions(job="j")).encode())
    assert msg.probe_reading == "wall-load"
    old = msg.model_dump()
    del old["probe_reading"]
    assert models.Meta.model_validate(old).probe_reading == "shepard"
    sink = HDF5Sink(tmp_path)
    sink.on_start(meta)
    sink.file.close()
    with h5py.File(tmp_path / "probes.h5") as f:
        assert f.attrs["probe_reading"] == "wall-load"
