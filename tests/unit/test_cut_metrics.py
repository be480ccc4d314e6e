"""On resume the metric CSVs are cut back to the checkpoint's frame, a torn last row included."""

from __future__ import annotations

from torchrl_impper.trainers.checkpoints import cut_metrics


def test_rows_after_the_checkpoint_and_a_torn_row_go(tmp_path):
    (tmp_path / "train").mkdir()
    loss, ret, ok = tmp_path / "train" / "loss.csv", tmp_path / "eval_return.csv", tmp_path / "ok.csv"
    loss.write_text("100,0.5\n200,0.25\n300,0.125\n4")  # a kill while writing the row of 400
    ret.write_text("200,10.0\n400,20.0\n")
    ok.write_text("100,1.0\n200,2.0\n")

    assert cut_metrics(tmp_path, 200) == (2, 3)  # files cut, rows dropped
    assert loss.read_text() == "100,0.5\n200,0.25\n"
    assert ret.read_text() == "200,10.0\n"
    assert ok.read_text() == "100,1.0\n200,2.0\n"
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["eval_return.csv", "loss.csv", "ok.csv", "train"]
    assert cut_metrics(tmp_path / "missing", 0) == (0, 0)
