"""Run figures are drawn from series.h5; a folder without one is refused clearly."""

import h5py
import numpy as np
import pytest

from fullmodel.plots import plot_run


def test_plots_are_written_with_the_far_end_correlation(tmp_path):
    y = np.linspace(0, 8, 5)[:, None] * np.ones((1, 9))
    with h5py.File(tmp_path / "series.h5", "w") as f:
        f["fields/time"] = [0.0, 1.0]
        f["fields/h"] = np.stack([np.ones((5, 9)), 1 + 0.1 * np.cos(y)])
        f["fields/A"] = np.stack([np.ones((5, 9)), 0.5 + 0.2 * np.cos(y)])
        f.attrs.update({"mesh.Lx": 16.0, "mesh.Ly": 8.0, "physics.delta0": 1.5})
    paths = plot_run(tmp_path)
    assert [p.name for p in paths] == ["surface_h.png", "profiles_far_end.png"]
    assert all(p.stat().st_size > 1000 for p in paths)


def test_a_folder_without_a_run_is_refused(tmp_path):
    with pytest.raises(FileNotFoundError, match="series.h5"):
        plot_run(tmp_path)
