"""agents.seed_stats: the confidence intervals of the multi-seed table."""

import csv

import numpy as np
import pytest

pytest.importorskip("rliable")

from agents.seed_stats import interval, main, score_matrix  # noqa: E402
from transport_env.errors import ConfigError  # noqa: E402


def _write(folder, rows):
    folder.mkdir(parents=True)
    with (folder / "results.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["policy", "seed", "converged", "speed_error_rel",
                                               "internal_force_N", "max_grasp_force_xy_N"])
        writer.writeheader()
        writer.writerows(rows)


def test_intervals_cover_the_point_and_shrink_to_it_when_every_run_agrees():
    rng = np.random.default_rng(0)
    mixed = (rng.random((3, 20)) < 0.6).astype(float)
    got = interval(mixed, np.mean)
    assert got.value == pytest.approx(mixed.mean())
    assert got.low < got.value < got.high and got.high - got.low > 0.1
    same = interval(np.ones((3, 20)), np.mean)
    assert (same.value, same.low, same.high) == (1.0, 1.0, 1.0)


def test_an_interval_is_the_same_whatever_ran_before():
    """The bootstrap is seeded: the same scores give the same interval in any process and
    after any use of NumPy's global generator, which is left as it was."""
    scores = np.random.default_rng(1).lognormal(size=(3, 10))
    first = interval(scores, np.median)
    # The legacy global generator on purpose: it is the one rliable draws from.
    np.random.seed(12345)  # noqa: NPY002
    np.random.random(7)  # noqa: NPY002
    before = np.random.get_state()[1].copy()  # noqa: NPY002
    assert interval(scores, np.median) == first
    assert np.array_equal(np.random.get_state()[1], before)  # noqa: NPY002


def test_a_report_folder_becomes_one_table_per_suite(tmp_path, capsys):
    rows = [{"policy": p, "seed": s, "converged": str(s % 2 == 0 or p == "a"), "speed_error_rel": 0.01 * s,
             "internal_force_N": 0.5, "max_grasp_force_xy_N": 1.0}
            for p in ("a", "b1", "b2") for s in range(6)]
    _write(tmp_path / "paper", rows)
    assert main([str(tmp_path), "--group", "A=a", "--group", "B=b1,b2"]) == 0
    out = capsys.readouterr().out
    assert "### paper" in out
    assert "| A | 1 | 6 | 100% [100%, 100%] | 100% [100%, 100%] |" in out  # mean, then IQM
    assert "| B | 2 | 6 | 50% [" in out
    # The same rows spread over two report folders (one per training run) give the same table.
    for folder, policies in (("one", ("a", "b1")), ("two", ("b2",))):
        _write(tmp_path / folder / "paper", [r for r in rows if r["policy"] in policies])
    assert main([str(tmp_path / "one"), str(tmp_path / "two"), "--group", "A=a", "--group", "B=b1,b2"]) == 0
    split = capsys.readouterr().out
    assert split.split("### paper")[1] == out.split("### paper")[1]
    # A group run on some suites only is left out of the others' tables.
    _write(tmp_path / "two" / "heavy", [r for r in rows if r["policy"] == "b2"])
    assert main([str(tmp_path / "one"), str(tmp_path / "two"), "--group", "A=a", "--group", "B=b2"]) == 0
    heavy = capsys.readouterr().out.split("### heavy")[1]
    assert "| B | 1 |" in heavy and "| A |" not in heavy
    # Written to a file, the tables come under the command that wrote them.
    out_file = tmp_path / "intervals.md"
    assert main([str(tmp_path / "one"), "--group", "A=a", "--out", str(out_file)]) == 0
    written = out_file.read_text()
    assert written.startswith(f"Regenerate with:\n\n```\npython -m agents.seed_stats {tmp_path / 'one'} "
                              f"--group A=a --out {out_file}\n```\n")
    assert "| A | 1 | 6 |" in written
    with pytest.raises(ConfigError, match="no rows"):
        score_matrix({"a": {}}, ["missing"], "converged")


def test_policies_that_share_no_episode_are_refused_by_name():
    rows = {"a": {0: {"converged": "True"}, 1: {"converged": "False"}}, "b": {5: {"converged": "True"}}}
    with pytest.raises(ConfigError, match=r"share no episode seed .*'a': \[0, 1\], 'b': \[5\]"):
        score_matrix(rows, ["a", "b"], "converged")
    assert score_matrix(rows, ["a"], "converged").tolist() == [[1.0, 0.0]]
