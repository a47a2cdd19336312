"""Training-curve plots from a run's log.csv."""

import numpy as np
import pytest

from grasping import curves


def _log(path, with_val=True):
    lines = ["step,time,wall_s,lr,total,score,add_s,width,direction,positives,it_per_s,val_total,val_score,"
             "val_add_s,val_width"]
    for s in range(10, 410, 10):
        val = f"{1.5 - s / 1000},{0.5},{0.01},{0.2}" if with_val and s % 100 == 0 else ",,,"
        lines.append(f"{s},0,0,0.001,{2 - s / 400},{0.4},{0.012},{0.3},{0.5},40,2.0,{val}")
    path.write_text("\n".join(lines) + "\n")
    return path


def test_read_and_plot(tmp_path):
    log = curves.read_log(_log(tmp_path / "log.csv"))
    assert len(log["step"]) == 40 and np.isnan(log["val_total"]).sum() == 36
    assert log["total"][0] == pytest.approx(2 - 10 / 400)
    out = curves.plot_curves(log, tmp_path / "c.png", smooth=5)
    assert out.stat().st_size > 5000
    assert curves.main([str(tmp_path / "log.csv"), "--out", str(tmp_path / "d.png")]) == 0
    assert (tmp_path / "d.png").is_file()


def test_bad_logs_are_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="no training log"):
        curves.read_log(tmp_path / "nothing.csv")
    (tmp_path / "x.csv").write_text("step,total\n1,2\n")
    with pytest.raises(ValueError, match=r"x\.csv: missing column\(s\) score, add_s, width"):
        curves.read_log(tmp_path / "x.csv")
