"""Renders and the ``python -m sim run`` command."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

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


def test_the_video_is_a_webm_that_browsers_play_and_decodes_frame_for_frame(tmp_path: Path) -> None:
    frames = [np.full((64, 96, 3), i * 20, dtype=np.uint8) for i in range(10)]
    path = write_video(tmp_path / "ep.webm", frames, fps=5)
    head = path.read_bytes()[:4096]
    assert head.startswith(b"\x1a\x45\xdf\xa3") and b"webm" in head and b"V_VP9" in head  # EBML, WebM, VP9
    cap = cv2.VideoCapture(str(path))
    decoded = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        decoded.append(frame[..., ::-1])
    assert len(decoded) == 10
    assert [int(round(f.mean())) for f in decoded] == pytest.approx([i * 20 for i in range(10)], abs=8)  # lossy, YUV
    with pytest.raises(ValueError, match="webm"):
        write_video(tmp_path / "ep.mp4", frames)


def test_cli_run_prints_the_table_and_renders(tmp_path: Path, capsys) -> None:
    assert main(["run", "--domain", "prisoner_escape", "--policy", "straight", "--episodes", "2",
                 "--render", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "| straight |" in out and "1000001" in out
    assert sorted(p.suffix for p in tmp_path.iterdir()) == [".png", ".png", ".webm", ".webm"]


def test_straight_policy_reaches_the_nearest_hideout() -> None:
    episodes = play("prisoner_escape", "straight", list(range(1_000_001, 1_000_021)))
    assert all(e["success"] == 1.0 for e in episodes)
