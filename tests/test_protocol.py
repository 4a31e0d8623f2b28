"""bbrl.protocol: the multi-seed report is read from run directories, by hand-written files."""

import csv
import json

import pytest
import yaml

from bbrl.protocol import config_change, main, read_run
from bbrl.tracking import RECORD_FIELDS


def _run(tmp_path, name, solved, standing, records, config):
    d = tmp_path / name
    d.mkdir()
    cols = ["episode", "train/solved_tasks", "train/n_tasks", "train/solved_standing", "perf/episode_s",
            "perf/update_s", "perf/elapsed_s"]  # fmt: skip
    with open(d / "metrics.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for e, (a, b) in enumerate(zip(solved, standing, strict=True), 1):
            w.writerow([e, a, 2, b, 10.0, 4.0, 10.0 * e])
    with open(d / "records.csv", "w", newline="") as f:
        w = csv.DictWriter(f, RECORD_FIELDS)
        w.writeheader()
        for r in records:
            w.writerow(dict(zip(RECORD_FIELDS, r, strict=True)))
    (d / "config_resolved.yaml").write_text(yaml.safe_dump(config))
    return d


RECORDS = [  # episode, kind, task, solved, stands, n_blocks, return, outcome
    (1, "greedy", "a", "False", "False", 3, -1.0, "max_blocks"),
    (1, "greedy", "b", "False", "False", 3, -1.0, "dead_end"),
    (1, "explore", "a", "True", "False", 2, 1.0, "solved"),  # solved by exploring, falls in the engine
    (1, "demo", "b", "True", "True", 4, 2.0, "solved"),  # a stored solution replayed: not the learner's rollout
    (2, "replay", "b", "True", "True", 4, 2.0, "solved"),  # a solution rebuilt: repeats an earlier success
    (2, "greedy", "a", "True", "True", 2, 1.0, "solved"),
    (2, "greedy", "b", "False", "False", 3, -1.0, "max_blocks"),
]


def test_a_run_is_read_back_with_first_successes_counted_over_every_rollout(tmp_path):
    d = _run(tmp_path, "s0", [0, 1], [0, 1], RECORDS, {"seed": 0, "agent": {"gamma": 0.9}})
    r = read_run(d)
    assert r.solved == [0, 1] and r.standing == [0, 1] and r.n_tasks == 2
    assert r.first_success == {"a": 1, "b": None}  # the exploring rollout of episode 1 counts, demo and replay do not
    assert r.first_standing_success == {"a": 2, "b": None}  # but it fell: standing only from episode 2
    assert r.greedy_outcomes == {"dead_end": 1, "max_blocks": 2, "solved": 1}  # greedy passes only
    assert r.seconds["episode total"] == 20.0 and r.seconds["Adam steps"] == 8.0
    assert r.wall_clock_s == 20.0


def test_the_change_of_an_ablation_is_computed_from_the_configs_ignoring_logging_and_seed():
    ref = {"seed": 0, "logger": {"record": "none"}, "agent": {"gamma": 0.9, "hindsight": True}}
    other = {"seed": 3, "logger": {"record": "every"}, "agent": {"gamma": 0.8, "hindsight": True}, "new": 1,
             "env": {"backend": {"seed": 3}}}  # fmt: skip
    assert config_change(other, ref) == ["agent.gamma=0.8", "new=1 (new)"]
    assert config_change(ref, other) == ["agent.gamma=0.9", "new=(absent)"]
    assert config_change(ref, ref) == []


def test_the_command_writes_the_summary_in_the_issues_form(tmp_path, capsys):
    cfg = {"seed": 0, "agent": {"hindsight": True}}
    s0 = _run(tmp_path, "s0", [0, 1], [0, 1], RECORDS, cfg)
    ab = _run(tmp_path, "ab", [1, 1], [1, 0], RECORDS, {"seed": 0, "agent": {"hindsight": False}})
    main(["--out", str(tmp_path / "out"), "--seed", f"0={s0}", "--ablation", f"nohs={ab}"])
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    seed = summary["seeds"]["0"]
    assert seed["best"] == 1 and seed["best_episode"] == 2 and seed["solved_at"] == {}  # fewer than 10 episodes
    assert seed["wall_clock_s"] == 20.0
    assert summary["ablations"]["nohs"]["change"] == ["agent.hindsight=False"]
    assert summary["ablations"]["nohs"]["solved"] == [1, 1] and summary["ablations"]["nohs"]["solved_standing"] == [
        1,
        0,
    ]
    text = (tmp_path / "out" / "tables.md").read_text()
    assert "| nohs | `agent.hindsight=False` | 2 |" in text
    with pytest.raises(SystemExit, match="no metrics.csv"):
        main(["--out", str(tmp_path / "o2"), "--seed", f"0={tmp_path / 'missing'}"])
    with pytest.raises(SystemExit, match="NAME=RUN_DIR"):
        main(["--out", str(tmp_path / "o3"), "--seed", "0"])
