"""bbrl.probe: walking a stored solution under a policy whose Q is known by construction."""

import pytest

from bbrl.env import AssemblyEnv
from bbrl.nets import SuccessorFeatures
from bbrl.policy import SuccessorFeaturePolicy
from bbrl.probe import main, probe
from bbrl.tasks import load_known_solutions, task_by_name


def test_an_untrained_residual_net_values_each_step_at_its_immediate_reward():
    # Ψ = φ(S, A) + U with U zero-initialised: Q(S, A) is the immediate reward, so along the
    # solution Q(sol) = r_t and G_t = r_t + γ G_{t+1}, with G at the last step = its reward
    env = AssemblyEnv([task_by_name("t01_column")], seed=0)
    net = SuccessorFeatures(widths=[4, 8], bf16=False, residual=True)
    policy = SuccessorFeaturePolicy(net)
    solution = load_known_solutions()["t01_column"]
    gamma = 0.5
    steps, solved = probe(env, policy, 0, solution, gamma)
    assert solved and len(steps) == len(solution)
    rewards = [s.q_solution for s in steps]
    assert steps[-1].ret == pytest.approx(rewards[-1], abs=1e-4)
    for a, b in zip(steps, steps[1:], strict=False):
        assert a.ret == pytest.approx(a.q_solution + gamma * b.ret, abs=1e-4)
    assert steps[-1].q_solution > 7.0  # the block that reaches the target earns the bonus B = 8 (less its field cost)
    for s in steps:
        assert s.q_argmax >= s.q_solution and (s.rank == 0) == (s.q_argmax == pytest.approx(s.q_solution))
    # the reach shares: only the last block reaches (B = 8); the untrained future expects nothing
    last = len(steps) - 1
    for s in steps:
        assert s.reach_ret == pytest.approx(8.0 * gamma ** (last - s.step))
        assert s.reach_solution == pytest.approx(8.0 if s.step == last else 0.0, abs=1e-4)


def test_the_command_names_an_unknown_task(tmp_path, capsys):
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from bbrl import config
    from bbrl.policy import save_policy

    net = SuccessorFeatures(widths=[4, 8], bf16=False, residual=True)
    config.register()
    with initialize_config_dir(config_dir=str(config.CONF_DIR), version_base="1.3"):
        cfg = compose("config")
    path = save_policy(tmp_path / "p.pt", net, {"widths": [4, 8], "bf16": False, "residual": True},
                       dict(OmegaConf.to_container(cfg.features)))  # fmt: skip
    assert main([str(path), "--tasks", "t99_nothing"]) == 2
    assert "no task 't99_nothing'" in capsys.readouterr().err
    assert main([str(tmp_path / "missing.pt")]) == 2


def test_retention_stores_the_plan_and_runs_the_runs_own_update_from_its_checkpoint(tmp_path):
    from hydra import compose, initialize_config_dir

    from bbrl import config
    from bbrl.probe import retention
    from bbrl.train import train

    config.register()
    with initialize_config_dir(config_dir=str(config.CONF_DIR), version_base="1.3"):
        cfg = compose("config", overrides=["debug=smoke", "tasks.names=[t01_column]", "agent.episodes=1",
                                           "logger.record=none"])  # fmt: skip
    train(cfg, tmp_path)
    ckpt = tmp_path / "checkpoints" / "last.pt"
    rows = retention(ckpt, "t01_column", iterations=2, copies=2)
    n_optim = int(cfg.agent.n_optim_iter)
    assert [steps for steps, _ in rows] == [rows[0][0], rows[0][0] + n_optim, rows[0][0] + 2 * n_optim]
    plan = load_known_solutions()["t01_column"]
    assert all(len(probe_steps) == len(plan) for _, probe_steps in rows)
    with pytest.raises(ValueError, match="needs a training checkpoint"):
        retention(tmp_path / "policy.pt", "t01_column", iterations=1)
    with pytest.raises(ValueError, match="no task 't99'"):
        retention(ckpt, "t99", iterations=1)
