"""Rendering of the single-vehicle envs: rgb_array frames, human mode without a display, RecordVideo."""

from __future__ import annotations

import logging

import gymnasium as gym
import numpy as np
import pytest

import phev_marl  # noqa: F401  (registers the Gymnasium ids)
from phev_marl import cycles
from phev_marl.envs import multimode_phev_v0
from phev_marl.envs import render as R

# UDDS from its first launch: the car moves from step ~20 on.
CYCLE = cycles.load("udds").segment(0, 120)
IDS = ("phev_marl/MultiModePHEV-Single-v0", "phev_marl/MultiModePHEV-Joint-v0")
CHARGE = {"phev_marl/MultiModePHEV-Single-v0": np.array([0.6], np.float32),
          "phev_marl/MultiModePHEV-Joint-v0": np.array([0.6, 1.0], np.float32)}


def _soc_pixels(frame: np.ndarray) -> int:
    return int(np.all(frame == R._SOC_RGB, axis=-1).sum())


def _badge(frame: np.ndarray) -> tuple[int, ...]:
    return tuple(int(c) for c in frame[4, 550])


@pytest.mark.parametrize("env_id", IDS)
def test_gym_make_rgb_array_frames_change_and_show_the_mode(env_id) -> None:
    env = gym.make(env_id, render_mode="rgb_array", cycle=CYCLE)  # no other argument needed
    assert env.metadata["render_modes"] == ["ansi", "rgb_array", "human"]
    assert env.metadata["render_fps"] == R.RENDER_FPS
    env.reset(seed=0)
    first = env.render()
    assert first.shape == (R.HEIGHT, R.WIDTH, 3) and first.dtype == np.uint8
    assert _badge(first) == (150, 150, 150)  # no step driven yet
    frames, modes = [first], []
    for _ in range(40):
        *_, info = env.step(CHARGE[env_id])
        frames.append(env.render())
        modes.append(int(info["mode"]))
    assert all(not np.array_equal(a, b) for a, b in zip(frames[:-1], frames[1:]))  # the clock alone changes
    assert _soc_pixels(frames[-1]) > _soc_pixels(frames[1])  # the SoC trace grows
    assert _badge(frames[-1]) == R._MODE_RGB[modes[-1]]  # the badge's colour is the step's mode
    assert 1 in modes  # series charging drew on the engine: its operating point is on the map
    x0, y0, x1, y1 = R._static(env.unwrapped.core.vehicle)[0].map_box
    panel = frames[-1][y0:y1, x0:x1].astype(int)
    assert np.any(np.all(np.abs(panel - R._OP_RGB.astype(int)) <= 1, axis=-1))
    env.close()


def test_pettingzoo_rgb_array_and_a_new_episode_starts_a_new_trace() -> None:
    env = multimode_phev_v0.parallel_env(cycle=CYCLE, render_mode="rgb_array")
    assert env.metadata["render_modes"] == R.RENDER_MODES
    env.reset(seed=0)
    act = {"mg1": np.array([0.6], np.float32), "mg2": np.array([1.0], np.float32)}
    for _ in range(60):
        env.step(act)
    long_trace = _soc_pixels(env.render())
    env.reset(seed=1)
    fresh = env.render()
    assert fresh.shape == (R.HEIGHT, R.WIDTH, 3) and fresh.dtype == np.uint8
    assert _soc_pixels(fresh) < long_trace


def test_a_frame_shows_steps_it_was_not_asked_for() -> None:
    """render() only now and then (RecordVideo's triggers): the SoC trace still has every step."""
    every = gym.make(IDS[1], render_mode="rgb_array", cycle=CYCLE)
    once = gym.make(IDS[1], render_mode="rgb_array", cycle=CYCLE)
    for env in (every, once):
        env.reset(seed=0)
    for _ in range(50):
        every.step(CHARGE[IDS[1]])
        every.render()
        once.step(CHARGE[IDS[1]])
    assert np.array_equal(every.render(), once.render())


def test_human_mode_without_a_display_logs_once_and_keeps_running(monkeypatch, caplog) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(R, "_HEADLESS_NOTED", False)
    caplog.set_level(logging.WARNING, logger="phev_marl.envs.render")
    env = gym.make(IDS[0], render_mode="human", cycle=CYCLE)
    env.reset(seed=0)
    for _ in range(3):
        env.step(CHARGE[IDS[0]])
    assert env.render() is None
    again = multimode_phev_v0.parallel_env(cycle=CYCLE, render_mode="human")
    again.reset(seed=0)
    notes = [r.getMessage() for r in caplog.records if "found no display" in r.getMessage()]
    assert len(notes) == 1 and "render_mode='rgb_array'" in notes[0]
    assert env.unwrapped._rendering.window.available is False  # no window, and no frame is drawn
    env.close()


@pytest.mark.filterwarnings("ignore:.*not in the possible render_modes")
def test_bad_render_mode_names_the_modes() -> None:
    with pytest.raises(ValueError, match=r"render_mode must be None or one of \['ansi', 'rgb_array', 'human'\]"):
        gym.make(IDS[0], render_mode="rgb")


def test_record_video_writes_a_video(tmp_path) -> None:
    pytest.importorskip("moviepy")
    from gymnasium.wrappers import RecordVideo

    env = RecordVideo(gym.make(IDS[1], render_mode="rgb_array", cycle=cycles.load("udds").segment(0, 40)),
                      str(tmp_path / "videos"), episode_trigger=lambda e: True, disable_logger=True)
    env.reset(seed=0)
    done = False
    while not done:
        *_, terminated, truncated, _ = env.step(CHARGE[IDS[1]])
        done = terminated or truncated
    env.close()
    assert list((tmp_path / "videos").glob("*.mp4"))


def test_pettingzoo_render_test_and_gymnasium_check_env_pass() -> None:
    from gymnasium.utils.env_checker import check_env
    from pettingzoo.test import render_test

    short = cycles.load("udds").segment(0, 30)
    render_test(lambda render_mode=None: multimode_phev_v0.env(cycle=short, render_mode=render_mode))
    for mode in R.RENDER_MODES:
        check_env(gym.make(IDS[1], render_mode=mode, cycle=short).unwrapped)
