"""The CPU-sized DMC proprio suite and its preset (docs/dmc_proprio_cpu.md): they resolve, and they learn.

The default tests plan the lead's sweep through the CLI (``--dry-run``: nothing is trained or written) and
check that the preset's values reach every run's config. The slow test trains DreamerV3 at the preset on one
task for a short budget and checks a return that an agent whose policy never changes stays far below.
"""

import json
from pathlib import Path

import pytest

import md_envs
from md_bench import agents
from md_bench.cli import main
from md_bench.config import flatten, parse_value
from md_bench.training import resolve_config, train
from md_bench.training.config import PRESETS, describe_protocol, make_config
from md_bench.training.cpu_presets import CPU_PRESETS, SUITE_PRESETS
from md_envs.suites import DMC_PROPRIO_CPU, SUITES

SUITE = PRESET = "dmc-proprio-cpu"
ALGOS = ("dreamerv3", "md")


def _dry_run(capsys, tmp_path, *extra):
    code = main(["run", "--suite", SUITE, "--algo", ",".join(ALGOS), "--seeds", "3", "--dry-run",
                 "--results", str(tmp_path), *extra])
    return code, capsys.readouterr()


def test_the_suite_is_its_tasks_from_proprio_at_action_repeat_2():
    specs = md_envs.suite_tasks(SUITE)
    assert [spec.task for spec in specs] == list(DMC_PROPRIO_CPU) and len(specs) >= 3
    dmc20 = {spec.task: spec for spec in SUITES["dmc20"]}
    for spec in specs:
        assert spec.obs_types == ("proprio",) and spec.gym_id == dmc20[spec.task].gym_id
        env = md_envs.make(spec.task, obs_type=spec.default_obs)
        try:
            assert md_envs.action_repeat(env) == spec.action_repeat == 2
            assert len(env.observation_space.shape) == 1  # a state vector, no pixels
        finally:
            env.close()
    # run directories keep the canonical suite of the task, so they match single runs of it
    assert md_envs.find_task(specs[0].task).suite == "dmc20"


def test_dry_run_plans_every_algo_task_and_seed_at_the_suites_preset(capsys, tmp_path):
    code, out = _dry_run(capsys, tmp_path)
    assert code == 0, out.err
    lines = out.out.splitlines()
    expected = {f"{a}/{t}/seed_{seed}" for a in ALGOS for t in DMC_PROPRIO_CPU for seed in range(3)}
    planned = {line.split()[1] for line in lines if line.startswith("  new ")}
    assert planned == expected
    assert f"{len(expected)} runs: {len(expected)} to start" in lines[0]
    for algo in ALGOS:
        cfg = make_config(algo, PRESET, DMC_PROPRIO_CPU[0])
        assert f"{algo}: {describe_protocol(cfg)}" in lines
        assert f"{cfg.run.steps} env steps" in describe_protocol(cfg)
    assert f"--preset {PRESET}" in out.out.split("each run is:")[1]
    assert not any(tmp_path.iterdir())  # a dry run writes nothing


COMMITTED = Path(__file__).resolve().parents[2] / "results" / "dmc_proprio_cpu" / "runs"


def test_committed_finished_runs_count_as_done_for_the_suites_sweep(capsys):
    """The committed runs' saved configs are what the sweep resolves today: a later sweep adds, not redoes."""
    metas = COMMITTED.glob("dmc20/*/*/*/run.json")
    done = sorted(str(p.parent.relative_to(COMMITTED / "dmc20")) for p in metas
                  if json.loads(p.read_text())["status"] == "done")
    assert done, f"no finished runs committed under {COMMITTED}"
    assert main(["run", "--suite", SUITE, "--algo", ",".join(ALGOS), "--seeds", "3", "--dry-run",
                 "--results", str(COMMITTED)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert sorted(line.split()[1] for line in lines if line.startswith("  done ")) == done


def test_every_preset_value_reaches_both_algos_configs():
    preset = CPU_PRESETS[PRESET]
    assert PRESET in PRESETS and SUITE_PRESETS[SUITE] == PRESET
    for algo in ALGOS:
        _, config_cls = agents.get(algo)
        base = config_cls.preset(preset.agent_preset)
        for task in DMC_PROPRIO_CPU:
            cfg = resolve_config(algo, PRESET, task, [f"run.seed={len(task)}"])
            flat = flatten(cfg.to_dict())
            assert cfg.preset == PRESET and cfg.env.obs == "proprio" and cfg.env.task == task
            for item in preset.overrides(has_md=hasattr(cfg.agent, "md")):
                key, _, text = item.partition("=")
                assert flat[key] == parse_value(cfg, key, text), key  # not undone by the algo's SCHEDULE
            # network sizes are the agent size preset's; only learning rates differ from it
            agent, ref = flatten(cfg.to_dict()["agent"]), flatten(base)
            changed = {k for k in ref if agent[k] != ref[k]}
            assert changed and all(k.endswith(".lr") for k in changed), changed
        wm, ac = cfg.agent.world_model, cfg.agent.actor_critic
        assert wm.optim.lr > base.world_model.optim.lr
        assert ac.actor_optim.lr > base.actor_critic.actor_optim.lr
        if algo == "md":  # MD's parts follow the part they are like: G the world model, the rest the critic
            md = cfg.agent.md
            assert md.generator.optim.lr == wm.optim.lr
            assert md.relay_optim.lr == md.critic_optim.lr == ac.critic_optim.lr
            assert md.relay.units == md.uncertainty.units == ac.critic.units  # sized like the critic (tiny)


def test_single_run_dry_run_resolves_the_preset(capsys):
    assert main(["run", "--algo", "md", "--env", DMC_PROPRIO_CPU[1], "--preset", PRESET, "--dry-run"]) == 0
    cfg = json.loads(capsys.readouterr().out)
    assert cfg["preset"] == PRESET and cfg["env"]["obs"] == "proprio"
    assert cfg["run"]["steps"] == make_config("md", PRESET, DMC_PROPRIO_CPU[1]).run.steps


def test_explicit_preset_wins(capsys, tmp_path):
    code, out = _dry_run(capsys, tmp_path, "--preset", "tiny")
    assert code == 0 and "dreamerv3: preset tiny" in out.out


@pytest.mark.parametrize("algo", ["dreamerv2", "plan2explore", "plan2explore_v3"])
def test_other_algos_join_at_their_own_schedule_and_learning_rates(algo, capsys, tmp_path):
    """The suite's budget, evaluation and observation; the algo's own SCHEDULE and learning rates."""
    preset = CPU_PRESETS[PRESET]
    _, config_cls = agents.get(algo)
    cfg = resolve_config(algo, PRESET, DMC_PROPRIO_CPU[0])
    flat = flatten(cfg.to_dict())
    for item in (*config_cls.SCHEDULE, *preset.run_settings):
        key, _, text = item.partition("=")
        assert flat[key] == parse_value(cfg, key, text), key
    sized = make_config("dreamerv3", PRESET, DMC_PROPRIO_CPU[0])
    assert cfg.env.obs == "proprio" and cfg.run.steps == sized.run.steps
    tiny = flatten(config_cls.preset(preset.agent_preset))
    assert {k: v for k, v in tiny.items() if k.endswith(".lr")} == {
        k: v for k, v in flatten(cfg.to_dict()["agent"]).items() if k.endswith(".lr")}
    code = main(["run", "--suite", SUITE, "--algo", algo, "--seeds", "1", "--dry-run", "--results",
                 str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0 and f"{algo}: preset {PRESET} = " in out and "its own reference schedule" in out
    assert f"batch {cfg.replay.batch_size} x {cfg.replay.batch_length}" in out


# The slow check: DreamerV3 at exactly the suite's preset on cup_catch, cut to its first 15k env steps (the
# third evaluation). The committed runs (results/dmc_proprio_cpu/runs/dmc20/dreamerv3/cup_catch/) evaluated
# the mode policy at 15k to 660.6, 395.4 and 525.8 (seeds 0, 1, 2; 0 at 5k on every seed), where doing
# nothing scores 198, the best constant action 100 and random actions 38 (docs/dmc_proprio_cpu.md). Seed 0
# reruns the first 15k env steps of the committed seed-0 run, so a change that slows or breaks learning
# shows up as a return below what no trivial policy reaches.
SLOW_TASK = "cup_catch"
SLOW = ["run.steps=15000"]
LEARNED = 300.0


@pytest.mark.slow
def test_dreamerv3_learns_cup_catch_at_the_suites_preset(tmp_path):
    cfg = resolve_config("dreamerv3", PRESET, SLOW_TASK, SLOW)
    result = train(cfg, tmp_path / "run")
    assert result.status == "done" and result.env_steps == cfg.run.steps
    assert result.last_eval >= LEARNED, (
        f"eval return {result.last_eval:.1f} at 15k (committed seeds 396-661; doing nothing 198)")
