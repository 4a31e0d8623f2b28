"""bbrl.evaluate end to end (in-process, Hydra-composed) and Rerun recordings read back."""

import io
import json
import sys

import pytest
import torch
from hydra import compose, initialize_config_dir

from bbrl.config import CONF_DIR, register
from bbrl.evaluate import evaluate
from bbrl.planners import BeamPolicy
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
    last = capsys.readouterr().out.rstrip().splitlines()[-1]
    assert last.startswith(f"solved {s['solved']}/2, of which {s['solved_standing']} stand in the engine")
    # t01 and t10 solved greedily are a column and a wall on the floor: they stand
    assert [t["stands"] for t in data["tasks"]] == [t["solved"] for t in data["tasks"]]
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


def test_evaluate_runs_the_planner_its_config_describes(tmp_path, monkeypatch):
    seen = []
    choose = BeamPolicy.choose

    def watched_choose(self, td):
        seen.append((self.width, self.plan_tolerance, self.plan_angle_tolerance_deg))
        return choose(self, td)

    monkeypatch.setattr(BeamPolicy, "choose", watched_choose)
    out = evaluate(cfg_for("policy=beam", "beam_width=9", "plan_tolerance=0.07", "plan_angle_tolerance_deg=2.5",
                           "tasks.names=[t01_column]", "trials=2", "max_steps=1"), tmp_path)  # fmt: skip
    assert set(seen) == {(9, 0.07, 2.5)}
    assert [(t["trial"], t["n_blocks"]) for t in out["tasks"]] == [(0, 1), (1, 1)]  # trials and max_steps too


class Terminal(io.StringIO):
    def isatty(self):
        return True


@pytest.mark.parametrize("tty", [True, False])
def test_a_progress_bar_counts_the_episodes_only_on_a_terminal(tmp_path, monkeypatch, tty):
    err = Terminal() if tty else io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    evaluate(cfg_for("policy=greedy", "tasks.names=[t01_column,t10_wall]"), tmp_path)
    text = err.getvalue()
    if tty:
        assert "2/2" in text and "solved" in text  # both episodes counted, with the running solved count
    else:
        assert text == ""
    err = Terminal()
    monkeypatch.setattr(sys, "stderr", err)
    evaluate(cfg_for("policy=greedy", "tasks.names=[t01_column]", "progress=false"), tmp_path)
    assert err.getvalue() == ""


def test_unknown_task_names_are_reported():
    from bbrl.tasks import TaskError

    cfg = cfg_for("tasks.names=[t99_nope]")
    with pytest.raises(TaskError, match="t99_nope"):
        evaluate(cfg, "/tmp/unused")


def test_a_trained_policy_is_evaluated_in_the_precision_checkpoint_bf16_names(tmp_path):
    shipped = CONF_DIR.parent / "outputs" / "reference" / "paper_protocol" / "seed0" / "policy.pt"
    trained = bool(torch.load(shipped, map_location="cpu", weights_only=False)["net_config"]["bf16"])
    asked = "false" if trained else "true"  # the other precision than the run's
    cfg = cfg_for("policy=checkpoint", f"checkpoint={shipped}", "tasks.names=[t01_column]", f"checkpoint_bf16={asked}")
    assert evaluate(cfg, tmp_path)["summary"]["bf16"] is (not trained)
    with pytest.raises(ValueError, match="checkpoint_bf16 must be trained, auto, true or false, got 'half'"):
        evaluate(cfg_for("policy=checkpoint", f"checkpoint={shipped}", "tasks.names=[t01_column]",
                         "checkpoint_bf16=half"), tmp_path)  # fmt: skip
