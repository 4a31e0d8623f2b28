"""bbrl.evaluate end to end (in-process, Hydra-composed) and Rerun recordings read back."""

import json

import pytest
from hydra import compose, initialize_config_dir

from bbrl.config import CONF_DIR, register
from bbrl.evaluate import evaluate
from bbrl.recording import entity_rows

register()


def cfg_for(*overrides):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose("evaluate", overrides=list(overrides))


def test_greedy_evaluation_writes_eval_json_recordings_and_the_solved_line(tmp_path, capsys):
    cfg = cfg_for("policy=greedy", "tasks.names=[t01_column,t10_wall]", "record=true")
    out = evaluate(cfg, tmp_path)
    data = json.loads((tmp_path / "eval.json").read_text())
    assert data == json.loads(json.dumps(out))
    assert [t["task"] for t in data["tasks"]] == ["t01_column", "t10_wall"]
    for t in data["tasks"]:
        assert set(t) >= {"task", "solved", "n_blocks", "return", "outcome", "placements"}
        assert len(t["placements"]) == t["n_blocks"]
    s = data["summary"]
    assert s["total"] == 2 and s["solved"] == sum(t["solved"] for t in data["tasks"])
    assert capsys.readouterr().out.rstrip().splitlines()[-1] == f"solved {s['solved']}/2"
    rec = tmp_path / "recordings" / "t01_column_trial0.rrd"
    rows = entity_rows(rec)
    n_steps = data["tasks"][0]["n_blocks"]
    for entity in ["/images/state", "/images/action", "/images/reward", "/images/obstacles", "/plots/reward"]:
        assert rows[entity] == n_steps, entity
    assert {"/scene/blocks", "/scene/targets", "/log"} <= set(rows)


def test_evaluation_on_task_files(tmp_path):
    f = tmp_path / "mine.yaml"
    f.write_text("name: my_column\ntargets: [[1.0, 1.5]]\n")
    cfg = cfg_for("policy=beam", "beam_width=16", "tasks=files", f"tasks.files=[{f}]")
    out = evaluate(cfg, tmp_path / "run")
    assert out["tasks"][0]["task"] == "my_column" and out["tasks"][0]["solved"]


def test_a_typo_or_a_wrong_type_in_the_config_fails_clearly():
    with pytest.raises(Exception, match="seed"):
        cfg_for("seed=abc")
    with pytest.raises(Exception, match="polcy"):
        cfg_for("polcy=beam")


def test_unknown_task_names_are_reported():
    from bbrl.tasks import TaskError

    cfg = cfg_for("tasks.names=[t99_nope]")
    with pytest.raises(TaskError, match="t99_nope"):
        evaluate(cfg, "/tmp/unused")
