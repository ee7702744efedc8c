"""``multiarm-sca modulation demo`` writes its figures; bad input is a one-line error."""

from __future__ import annotations

import numpy as np

from multiarm_sca.cli import main
from multiarm_sca.commands.modulation import FIGURES


def test_demo_writes_all_figures(tmp_path, capsys):
    assert (
        main(
            ["modulation", "demo", "--out", str(tmp_path), "--resolution", "24", "--density", "0.5"]
        )
        == 0
    )
    printed = capsys.readouterr().out.split()
    assert printed == [str(tmp_path / f"{name}.png") for name in FIGURES]
    import matplotlib.image as mpimg

    for name in FIGURES:
        data = (tmp_path / f"{name}.png").read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n"
        img = mpimg.imread(tmp_path / f"{name}.png")
        assert img.shape[0] > 300 and img.shape[1] > 500
        # not blank: obstacles, streamlines and trajectories give many distinct colours
        assert len(np.unique(img.reshape(-1, img.shape[2]), axis=0)) > 200


def test_demo_rejects_a_tiny_grid(tmp_path, capsys):
    rc = main(["modulation", "demo", "--out", str(tmp_path), "--resolution", "3"])
    assert rc == 2
    assert capsys.readouterr().err.startswith("error: --resolution=3")
