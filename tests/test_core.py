import math

import numpy as np
import pytest

from chemcompact_core import geometry as G
from chemcompact_core.cells import bin_points, cell_index
from chemcompact_core.errors import InputError
from chemcompact_core.npz import NpzFormat, read_npz, write_npz
from chemcompact_core.region import Region, porosity


def _pack(dim, n=40, seed=0):
    rng = np.random.default_rng(seed)
    return rng.random((n, dim)), 0.08 + 0.04 * rng.random(n)


def test_region_volume_box_and_cylinder():
    assert Region.box([0, 0], [2, 3], thickness=0.5).volume == 3.0
    assert Region.box([0, 0, 0], [1, 2, 3]).volume == 6.0
    cyl = Region.cylinder([0.5, 0.5], 0.4, 0.0, 2.0)
    assert cyl.volume == math.pi * 0.4 ** 2 * 2.0 and cyl.dim == 3 and (cyl.zlo, cyl.zhi) == (0.0, 2.0)
    assert Region.from_bounds([0, 0, 0], [1, 1, 2], shape="cylinder", radius=0.4).center.tolist() == [0.5, 0.5]


def test_region_rejects_bad_input():
    with pytest.raises(InputError, match="hi"):
        Region.box([0, 0], [1, -1])
    with pytest.raises(InputError, match="radius"):
        Region.cylinder([0, 0], -1.0, 0.0, 1.0)
    with pytest.raises(InputError, match="shape"):
        Region("sphere", [0, 0], [1, 1])


def test_porosity_matches_geometry_bit_for_bit():
    c, r = _pack(2)
    assert porosity(c, r, Region.box([0, 0], [1, 1])) == G.porosity_2d(c, r, [0, 0], [1, 1])
    c, r = _pack(3)
    lo, hi = [0, 0, 0], [1, 1, 1]
    assert porosity(c, r, Region.box(lo, hi), rel_tol=1e-4) == G.porosity_3d_box(c, r, lo, hi, rel_tol=1e-4)
    ref = G.porosity_3d_cylinder(c, r, [0.5, 0.5], 0.45, 0.0, 1.0, rel_tol=1e-4)
    assert porosity(c, r, Region.cylinder([0.5, 0.5], 0.45, 0.0, 1.0), rel_tol=1e-4) == ref
    # a cylinder along x: the same pack with its axes turned
    turned = c[:, [2, 0, 1]]
    assert porosity(turned, r, Region.cylinder([0.5, 0.5], 0.45, 0.0, 1.0, axis=0), rel_tol=1e-4) == ref
    phi, err = porosity(c, r, Region.box(lo, hi), rel_tol=1e-4, return_error=True)
    assert 0 < err < 1e-4 and 0 < phi < 1


def test_cells_bin_and_index_agree():
    rng = np.random.default_rng(1)
    x = rng.random((200, 3)) * 1.2 - 0.1                  # some points outside: clamped to border cells
    lo, ncell = np.zeros(3), np.array([4, 5, 3], np.int64)
    start, order, cell = bin_points(x, lo, 0.25, ncell)
    assert start[-1] == 200 and sorted(order.tolist()) == list(range(200))
    for p in range(200):
        assert cell[p] == cell_index(x[p], lo, 0.25, ncell)
        assert p in order[start[cell[p]]:start[cell[p] + 1]]
    assert cell_index(np.array([0.3, 0.6, 0.1]), lo, 0.25, ncell) == (1 * 5 + 2) * 3 + 0


FMT = NpzFormat(what="test file", writer="write_test", tag="chemcompact-test", version=2, required=("a",))


def test_npz_roundtrip_and_errors(tmp_path):
    p = write_npz(tmp_path / "f.npz", FMT, {"a": np.arange(3), "b": np.array(1.5)})
    d = read_npz(p, FMT)
    assert d["a"].tolist() == [0, 1, 2] and float(d["b"]) == 1.5 and str(d["format"]) == "chemcompact-test"
    assert list(read_npz(p, FMT, keys=lambda k: k == "a")) == ["a"]
    with pytest.raises(InputError, match="does not exist"):
        read_npz(tmp_path / "none.npz", FMT)
    with pytest.raises(InputError, match="version 2, this code reads 3"):
        read_npz(p, NpzFormat("test file", "write_test", tag="chemcompact-test", version=3))
    with pytest.raises(InputError, match="is not a test file: give"):
        read_npz(p, NpzFormat("test file", "write_test", tag="other"))
    with pytest.raises(InputError, match="lacks c"):
        read_npz(p, NpzFormat("test file", "write_test", required=("a", "c")))
    whole = p.read_bytes()
    for name, data in (("trunc.npz", whole[: len(whole) // 2]), ("junk.npz", b"not a zip")):
        (tmp_path / name).write_bytes(data)
        with pytest.raises(InputError, match="truncated, corrupt or not an npz") as e:
            read_npz(tmp_path / name, FMT)
        assert "\n" not in str(e.value) and name in str(e.value) and "delete it and rerun" in str(e.value)
    bad = bytearray(whole)
    i = whole.index(b"\x93NUMPY", whole.index(b"b.npy")) + 130     # inside b's data: CRC error
    bad[i] ^= 0xFF
    (tmp_path / "crc.npz").write_bytes(bytes(bad))
    with pytest.raises(InputError, match="truncated, corrupt"):
        read_npz(tmp_path / "crc.npz", FMT)


def test_npz_untagged_format_writes_only_the_arrays(tmp_path):
    fmt = NpzFormat(what="pack", writer="Pack.save")
    p = write_npz(tmp_path / "pack", fmt, {"x": np.ones(2)})
    assert p == tmp_path / "pack" and p.is_file() and list(read_npz(p, fmt)) == ["x"]


def test_file_readers_turn_a_truncated_file_into_one_line(tmp_path):
    from dem.packing import Pack
    from porescale.openpnm_io import load_openpnm
    from porescale.snapshot import Snapshot, read_snapshot, write_snapshot

    c, r = _pack(2, n=5)
    pack = Pack(centers=c, radii=r, lo=np.zeros(2), hi=np.ones(2), dim=2, info={"k": 1})
    back = Pack.load(pack.save(tmp_path / "pack.npz"))
    assert np.array_equal(back.centers, c) and back.info == {"k": 1}
    snap = write_snapshot(tmp_path / "stage.npz", Snapshot(centers=c, radii=r, lo=[0, 0], hi=[1, 1]))
    for name, load in (("pack.npz", Pack.load), ("stage.npz", read_snapshot), ("stage.npz", load_openpnm)):
        whole = (tmp_path / name).read_bytes()
        cut = tmp_path / f"cut_{name}"
        cut.write_bytes(whole[: len(whole) // 2])
        with pytest.raises(InputError, match="truncated, corrupt or not an npz") as e:
            load(cut)
        assert "\n" not in str(e.value) and str(cut) in str(e.value)
    with pytest.raises(InputError, match="lacks pore.coords"):
        load_openpnm(snap)
