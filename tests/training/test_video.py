"""Videos: GIF files that decode to the frames written, evaluation videos from the loop, open-loop videos."""

import csv

import gymnasium as gym
import numpy as np
import pytest
import torch

import md_envs
from md_bench import agents
from md_bench.agents.dreamerv3 import DreamerV3, DreamerV3Config
from md_bench.config import apply_overrides
from md_bench.errors import UserError
from md_bench.training import make_config, train
from md_bench.training import video as video_mod
from md_bench.training.openloop import openloop_frames
from md_bench.training.video import frame_grid, log_video, read_gif, write_video
from tests.training.probe_agent import ProbeAgent, ProbeConfig


def _frames(n=7, size=16):
    t = np.arange(n)[:, None, None, None]
    frames = np.zeros((n, size, size, 3), np.uint8)
    frames[..., 0] = (t * 30)[..., 0]  # a colour per frame
    frames[:, : size // 2, :, 2] = 255
    return frames


def test_gif_decodes_to_the_frames_written(tmp_path):
    frames = _frames()
    path = write_video(tmp_path / "v", frames, fps=25)
    assert path.suffix == ".gif"
    np.testing.assert_array_equal(read_gif(path), frames)
    still = np.concatenate([frames[:2], np.repeat(frames[2:3], 4, 0), frames[3:]])  # repeats are merged
    np.testing.assert_array_equal(read_gif(write_video(tmp_path / "still", still, fps=10)), still)


def test_mp4_is_refused_in_one_line_without_imageio_ffmpeg():
    if video_mod._have("imageio_ffmpeg"):
        pytest.skip("imageio-ffmpeg is installed here")
    with pytest.raises(UserError, match="mp4 needs imageio and imageio-ffmpeg"):
        apply_overrides(
            make_config("dreamerv3", "tiny", "three_ring"), ["run.video_every=1", "run.video_format=mp4"]
        )


class _Writer:
    def __init__(self):
        self.calls = []

    def add_video(self, tag, video, step, fps):
        self.calls.append(("video", tag, tuple(video.shape), step, fps))

    def add_image(self, tag, image, step, dataformats):
        self.calls.append(("image", tag, image.shape, step, dataformats))


def test_tensorboard_gets_a_video_with_moviepy_else_an_image_grid(monkeypatch):
    frames = _frames(n=20)
    writer = _Writer()
    monkeypatch.setattr(video_mod, "_have", lambda name: name != "moviepy")
    assert log_video(writer, "eval/video", frames, 100, fps=10) == "grid"
    assert writer.calls[-1] == ("image", "eval/video_grid", (2 * 16, 8 * 16, 3), 100, "HWC")
    grid = frame_grid(frames)
    np.testing.assert_array_equal(grid[:16, 16:32], frames[1])  # 16 evenly spaced frames of 20
    monkeypatch.setattr(video_mod, "_have", lambda name: True)
    assert log_video(writer, "eval/video", frames, 100, fps=10) == "video"
    assert writer.calls[-1] == ("video", "eval/video", (1, 20, 3, 16, 16), 100, 10)


def test_the_loop_writes_an_evaluation_video_every_k_evaluations(tmp_path, monkeypatch):
    real_get = agents.get
    monkeypatch.setattr(agents, "get", lambda a: (ProbeAgent, ProbeConfig) if a == "probe" else real_get(a))
    cfg = apply_overrides(
        make_config("probe", "tiny", "three_ring"),
        ["run.steps=1000", "run.prefill=100", "run.train_ratio=8", "run.eval_every=250",
         "run.eval_episodes=1", "run.checkpoint_every=1000", "run.tensorboard=false", "run.progress=false",
         "replay.batch_size=4", "replay.batch_length=8", "run.video_every=2", "run.openloop_every=1"],
    )
    assert make_config("probe", "tiny", "three_ring").run.video_every == 0, "off in the tiny preset"
    train(cfg, tmp_path / "run")
    videos = sorted(p.name for p in (tmp_path / "run" / "videos").iterdir())
    assert videos == ["eval_0000000250.gif", "eval_0000000750.gif"], "evaluations 0 and 2; no world model"
    with open(tmp_path / "run" / "eval.csv") as handle:
        seed = int(next(r for r in csv.DictReader(handle) if r["step"] == "750")["seed"])
    env = md_envs.make("three_ring")  # the probe's mode policy acts with zeros: replay its episode
    obs, _ = env.reset(seed=seed)
    first, steps, done = obs, 0, False
    while not done:
        _, _, terminated, truncated, _ = env.step(np.zeros(env.action_space.shape, np.float32))
        steps, done = steps + 1, terminated or truncated
    frames = read_gif(tmp_path / "run" / "videos" / "eval_0000000750.gif")
    assert frames.shape == (steps + 1, 64, 64, 3), "one frame per observation, reset included"
    assert np.abs(frames[0].astype(int) - first).mean() < 2.0


def test_openloop_video_imagines_without_seeing_the_frames_after_the_context():
    cfg = DreamerV3Config.preset("tiny")
    obs_space = gym.spaces.Box(0, 255, (64, 64, 3), np.uint8)
    agent = DreamerV3(cfg, obs_space, gym.spaces.Box(-1, 1, (2,), np.float32), "cpu")
    g = torch.Generator().manual_seed(0)
    batch = {
        "obs": torch.randint(0, 256, (2, 8, 64, 64, 3), generator=g, dtype=torch.uint8),
        "action": torch.rand(2, 8, 2, generator=g) * 2 - 1,
        "reward": torch.zeros(2, 8),
        "is_first": torch.zeros(2, 8, dtype=torch.bool),
        "is_last": torch.zeros(2, 8, dtype=torch.bool),
        "is_terminal": torch.zeros(2, 8, dtype=torch.bool),
    }
    frames = openloop_frames(agent.wm, batch, context=3, seed=5)
    assert frames.shape == (8, 3 * 64, 2 * 64, 3) and frames.dtype == np.uint8
    true = batch["obs"].numpy()
    np.testing.assert_array_equal(frames[:, :64, 64:], true[1])  # top row: the true frames
    model = frames[:, 64:128].astype(int)
    error = frames[:, 128:].astype(int)
    np.testing.assert_array_equal(error[:, :, :64], ((model[:, :, :64] - true[0]) // 2 + 128).clip(0, 255))
    changed = dict(batch, obs=batch["obs"].clone())
    changed["obs"][:, 3:] = 0  # frames after the context: the prediction must not see them
    again = openloop_frames(agent.wm, changed, context=3, seed=5)
    np.testing.assert_array_equal(again[:, 64:128], frames[:, 64:128])
    changed["obs"][:, 2] = 0  # a context frame: the prediction changes
    moved = openloop_frames(agent.wm, changed, context=3, seed=5)
    assert not np.array_equal(moved[:, 64:128], frames[:, 64:128])
