"""HDF5 interop in robomimic's layout: export and import back losslessly."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
from conftest import make_spec, write_dataset

from mimicd.data import DatasetError, from_hdf5, load, read_info, to_hdf5


@pytest.mark.parametrize("hetero", [False, True])
def test_round_trip_is_exact(tmp_path, hetero):
    spec = make_spec(n_agents=3, env_state=True, hetero=hetero)
    write_dataset(tmp_path / "ds", spec, [4, 9, 3], tasks=("b", "a"))
    to_hdf5(tmp_path / "ds", tmp_path / "ds.hdf5")
    with h5py.File(tmp_path / "ds.hdf5") as f:
        demo = f["data/demo_1"]
        assert demo.attrs["num_samples"] == 9
        assert demo["obs/agent_2_state"].shape == (9, 2)
        assert demo["actions"].shape == (9, 2 + 2 + (3 if hetero else 2))
        assert demo["dones"][()].tolist() == [0] * 8 + [1]
        assert json.loads(f["data"].attrs["env_args"])["env_kwargs"]["fps"] == 10
    from_hdf5(tmp_path / "ds.hdf5", tmp_path / "back")
    a, b = load(tmp_path / "ds"), load(tmp_path / "back")
    assert set(a.keys(True, True)) == set(b.keys(True, True))
    assert (a == b).all()
    ia, ib = read_info(tmp_path / "ds"), read_info(tmp_path / "back")
    assert (ia.spec, ia.tasks, ia.episode_tasks, ia.episode_lengths) == (
        ib.spec,
        ib.tasks,
        ib.episode_tasks,
        ib.episode_lengths,
    )


def test_foreign_or_corrupt_hdf5_is_rejected(tmp_path):
    with h5py.File(tmp_path / "other.hdf5", "w") as f:
        f.create_group("data/demo_0/obs")
    with pytest.raises(DatasetError, match="mimicd_agents"):
        from_hdf5(tmp_path / "other.hdf5", tmp_path / "out")
    (tmp_path / "bad.hdf5").write_bytes(b"not hdf5")
    with pytest.raises(DatasetError, match="corrupt"):
        from_hdf5(tmp_path / "bad.hdf5", tmp_path / "out")
    assert not (tmp_path / "out").exists()
    write_dataset(tmp_path / "ds", make_spec(), [3])
    to_hdf5(tmp_path / "ds", tmp_path / "ds.hdf5")
    with pytest.raises(FileExistsError):
        to_hdf5(tmp_path / "ds", tmp_path / "ds.hdf5")
    np.testing.assert_equal(h5py.File(tmp_path / "ds.hdf5")["data"].attrs["total"], 3)
