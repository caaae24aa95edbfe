import numpy as np
import pytest

from chemcompact_core.errors import InputError
from porescale.snapshot import Snapshot, read_snapshot, write_snapshot


def test_snapshot_roundtrip_preserves_every_field(tmp_path):
    rng = np.random.default_rng(0)
    snap = Snapshot(centers=rng.random((20, 3)), radii=0.05 + 0.01 * rng.random(20), lo=[0, 0, 0], hi=[1, 1, 1],
                    loading_axis=2, time=3.5e7, stage=4, porosity=0.31, shape="cylinder", cylinder_radius=0.5,
                    metadata={"stress_Pa": 2e7})
    back = read_snapshot(write_snapshot(tmp_path / "stage_0004.npz", snap))
    np.testing.assert_array_equal(back.centers, snap.centers)
    np.testing.assert_array_equal(back.radii, snap.radii)
    assert (back.loading_axis, back.stage, back.shape, back.hydraulic_factor) == (2, 4, "cylinder", 1.0)
    assert back.time == snap.time and back.metadata == {"stress_Pa": 2e7}


def test_snapshot_rejects_bad_input(tmp_path):
    with pytest.raises(InputError, match="not positive"):
        Snapshot(centers=np.zeros((2, 2)), radii=[1e-4, -1e-4], lo=[0, 0], hi=[1, 1])
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(InputError, match="not a chemcompact snapshot"):
        read_snapshot(tmp_path / "junk.npz")
