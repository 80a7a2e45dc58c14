"""Renders and the ``python -m sim run`` command."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

import sim
from sim.cli import main, play
from sim.render import draw_state, write_png, write_video


def test_state_png_shows_the_scene(tmp_path: Path) -> None:
    env = sim.make("prisoner_escape", reward="piece", render_mode="rgb_array")
    env.reset(seed=4)
    for _ in range(5):
        env.step(np.array([15.0, -2.0]))
    img = env.render()
    assert img is not None and img.dtype == np.uint8 and img.shape == (800, 800, 3)
    costmap = np.zeros((243, 243))
    costmap[100:140, 100:140] = 1.0
    with_cost = draw_state(env.engine, 0, costmap=costmap)
    assert not np.array_equal(img, with_cost)
    path = write_png(tmp_path / "state.png", img)
    back = cv2.imread(str(path))[..., ::-1]
    np.testing.assert_array_equal(back, img)
    # The evader's yellow marker sits at its position.
    x, y = env.engine.state.evader_pos[0] * 800 / 2428
    assert tuple(img[int(round(799 - y)), int(round(x))]) == (250, 230, 40)


def test_video_is_written(tmp_path: Path) -> None:
    frames = [np.full((64, 96, 3), i * 20, dtype=np.uint8) for i in range(10)]
    path = write_video(tmp_path / "ep.mp4", frames, fps=5)
    cap = cv2.VideoCapture(str(path))
    count = 0
    while cap.read()[0]:
        count += 1
    assert count == 10


def test_cli_run_prints_the_table_and_renders(tmp_path: Path, capsys) -> None:
    assert main(["run", "--domain", "prisoner_escape", "--policy", "straight", "--episodes", "2",
                 "--render", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "| straight |" in out and "1000001" in out
    assert sorted(p.suffix for p in tmp_path.iterdir()) == [".mp4", ".mp4", ".png", ".png"]


def test_straight_policy_reaches_the_nearest_hideout() -> None:
    episodes = play("prisoner_escape", "straight", list(range(1_000_001, 1_000_021)))
    assert all(e["success"] == 1.0 for e in episodes)
