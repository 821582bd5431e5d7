"""Each algorithm on its own reference protocol: presets, run schedules through the loop, run.json curves."""

import json

import gymnasium as gym
import numpy as np
import pytest
import torch

from md_bench import agents
from md_bench.agents.dreamerv3 import DreamerV3Config
from md_bench.cli import main
from md_bench.config import apply_overrides
from md_bench.training import make_config, train
from md_bench.training.config import describe_protocol, reference_preset
from md_bench.training.env_pool import EnvPool
from md_envs.wrappers import ActionRepeat

# algo: (reference preset, batch length, train ratio, prefill, pretraining updates)
PROTOCOLS = {
    "dreamerv3": ("dmc", 64, 512.0, 1024, 0),
    "dreamerv2": ("dmc", 50, 160.0, 1000, 100),
    "plan2explore": ("dmc", 50, 160.0, 1000, 100),
    "plan2explore_v3": ("dmc", 64, 512.0, 1024, 0),
    "md": ("paper", 64, 512.0, 1024, 0),
    "md_literal": ("paper", 64, 512.0, 1024, 0),
}


def test_dmc_preset_is_dreamerv3s_dmc_vision_config():
    dmc = DreamerV3Config.preset("dmc")
    assert dmc == DreamerV3Config.preset("small")
    wm, ac = dmc.world_model, dmc.actor_critic
    assert (wm.rssm.deter, wm.rssm.hidden, wm.encoder.cnn_depth, wm.decoder.cnn_depth) == (512, 512, 32, 32)
    for head in (wm.reward, wm.cont, ac.actor, ac.critic):  # dmc_vision: .*\.layers 2, .*\.units 512
        assert (head.layers, head.units) == (2, 512)
    paper = DreamerV3Config.preset("paper")
    sizes = (paper.world_model.reward.layers, paper.world_model.rssm.hidden, paper.actor_critic.actor.units)
    assert sizes == (5, 1024, 1024)


@pytest.mark.parametrize("algo", list(PROTOCOLS))
def test_each_algo_gets_its_reference_preset_and_schedule(algo):
    preset, length, ratio, prefill, pretrain = PROTOCOLS[algo]
    assert reference_preset(algo) == preset
    cfg = make_config(algo, preset, "walker_walk")
    assert (cfg.replay.batch_size, cfg.replay.batch_length, cfg.run.train_ratio, cfg.run.prefill,
            cfg.run.pretrain) == (16, length, ratio, prefill, pretrain)
    again = apply_overrides(cfg, ["run.train_ratio=64", "run.pretrain=3"])  # still overridable
    assert (again.run.train_ratio, again.run.pretrain) == (64.0, 3)
    tiny = make_config(algo, "tiny", "walker_walk")  # the CPU smoke schedule is one for all algos
    assert (tiny.replay.batch_length, tiny.run.train_ratio, tiny.run.prefill, tiny.run.pretrain) == (
        32, 128.0, 256, 0)


class _Recorder(torch.nn.Module):
    """Records the first training act's is_first, the training acts and each update's batch shape."""

    def __init__(self, cfg, obs_space, act_space, device):
        super().__init__()
        self.act_space = act_space
        self.acts, self.first_is_first, self.updates = 0, None, []

    def init_policy_state(self, n):
        return torch.zeros(n)

    def act(self, obs, is_first, state, mode):
        if not mode:
            if self.first_is_first is None:
                self.first_is_first = is_first.tolist()
            self.acts += 1
        action = torch.as_tensor(np.stack([self.act_space.sample() for _ in range(obs.shape[0])]))
        return action, state

    def update(self, batch):
        self.updates.append(tuple(batch["reward"].shape))
        return {"loss/probe": torch.zeros(())}

    def state_dict(self, *args, **kwargs):
        return {}

    def load_state_dict(self, state, strict=True):
        return None


@pytest.mark.parametrize("algo", list(PROTOCOLS))
def test_the_schedule_reaches_the_loop(algo, tmp_path, monkeypatch):
    preset, length, ratio, prefill, pretrain = PROTOCOLS[algo]
    recorders = []
    real_get = agents.get

    def get(name):
        _, config_cls = real_get(name)

        def make(*args):
            recorders.append(_Recorder(*args))
            return recorders[-1]

        return make, config_cls

    monkeypatch.setattr(agents, "get", get)
    acted = 25  # policy steps after the prefill (Three-Ring: action repeat 1)
    cfg = apply_overrides(make_config(algo, preset, "three_ring"), [
        "env.obs=state", f"run.steps={prefill + acted}", "run.eval_episodes=0", "run.tensorboard=false",
        "run.progress=false", "run.checkpoint_every=100000", "run.log_every=1", "replay.capacity=5000"])
    train(cfg, tmp_path / "run")
    agent = recorders[0]
    rows = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    per_step = ratio / (16 * length)  # 0.5 (V3: one update every 2 policy steps), 0.2 (V2: every 5)
    expected = [prefill] * pretrain  # pretraining updates when the prefill ends, before the first act
    for k in range(1, acted + 1):
        expected += [prefill + k] * (int(k * per_step) - int((k - 1) * per_step))
    assert [row["step"] for row in rows] == expected  # the env step (= policy step here) of each update
    assert agent.acts >= acted and set(agent.updates) == {(16, length)}
    assert agent.first_is_first == [True]  # the carry starts from the initial state, not a zero latent
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    assert meta["updates"] == len(expected) and meta["config"]["run"]["pretrain"] == pretrain


def test_run_json_names_the_evaluation_and_the_training_curve(tmp_path):
    cfg = apply_overrides(make_config("dreamerv3", "tiny", "three_ring"), [
        "env.obs=state", "run.steps=60", "run.prefill=60", "run.eval_episodes=1", "run.tensorboard=false",
        "run.progress=false"])
    train(cfg, tmp_path / "run")
    curves = json.loads((tmp_path / "run" / "run.json").read_text())["curves"]
    assert curves["eval.csv"]["curve"] == "evaluation" and curves["eval.csv"]["policy"] == "mode"
    assert curves["scores.csv"]["curve"] == "training" and curves["scores.csv"]["policy"] == "sampled"


class _Counter(gym.Env):
    """Ten frames per episode; each step returns reward 1."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        return np.zeros(1, np.float32), 1.0, False, self.t >= 10, {}


def test_cut_short_repeats_count_only_the_frames_taken():
    pool = EnvPool(lambda: ActionRepeat(_Counter(), 3), 1, [0])
    frames, steps, episodes = 0, 0, []
    while not episodes:
        rows, taken, episodes = pool.step(np.zeros((1, 1), np.float32))
        frames, steps = frames + taken, steps + 1
    assert (steps, frames) == (4, 10)  # 3 + 3 + 3 + 1 frames, not 4 x 3 = 12
    assert episodes[0].length == 10 and episodes[0].ret == 10.0


def test_sweep_dry_run_prints_each_algos_preset_and_schedule(tmp_path, capsys):
    code = main(["run", "--suite", "dmc20", "--algo", "dreamerv3,dreamerv2,plan2explore,md", "--seeds", "1",
                 "--dry-run", "--results", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0
    lines = {line.split(":")[0]: line for line in out.splitlines() if line.split(":")[0] in PROTOCOLS}
    assert set(lines) == {"dreamerv3", "dreamerv2", "plan2explore", "md"}
    for algo, line in lines.items():
        cfg = make_config(algo, reference_preset(algo), "walker_walk")
        assert line == f"{algo}: {describe_protocol(cfg)}"
    assert "preset dmc = DreamerV2's DMC configuration" in lines["dreamerv2"]
    assert "train ratio 160 = 0.2 updates per policy step, one every 5 policy steps" in lines["dreamerv2"]
    assert "prefill 1000 policy steps, 100 pretraining updates" in lines["dreamerv2"]
    assert "preset paper = the MD paper's table" in lines["md"]
    assert "--preset dmc" in out and "--preset paper" not in out.split("each run is:")[1]
    capsys.readouterr()
    assert main(["run", "--suite", "dmc20", "--algo", "dreamerv2", "--seeds", "1", "--preset", "small",
                 "--dry-run", "--results", str(tmp_path)]) == 0
    assert "dreamerv2: preset small" in capsys.readouterr().out  # --preset still chooses
