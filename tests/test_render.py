"""Rendering: the animation's frames show exactly the recorded vehicles; collisions are marked."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from uamp.algos.rule_based import RULE_BASED
from uamp.cli import app
from uamp.config import build_env_config
from uamp.render import FrameDrawer, RenderError, record_episode, write_animation, write_time_space
from uamp.scenarios import load_preset


class AlwaysAccelerate:
    env_overrides: dict = {}

    def reset(self) -> None:
        pass

    def act(self, observations, infos):
        return {a: 1 for a in observations}


def _positions(vehicles):
    return sorted((round(v["x_m"], 3), v["lane"]) for v in vehicles)


def test_every_drawn_frame_matches_the_trace_and_the_gif_has_one_image_per_frame(small, tmp_path):
    cfg = build_env_config(None, {**load_preset("3lane"), **small})
    trace = record_episode(RULE_BASED["mvcm"](cfg), cfg, seed=3, method="MVCM")
    assert len(trace.frames) > 20
    assert max(sum(v["av"] for v in f["vehicles"]) for f in trace.frames) >= 2
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    drawer = FrameDrawer(trace, ax)
    for i, frame in enumerate(trace.frames):
        drawer.draw(i)
        avs = [v for v in frame["vehicles"] if v["av"]]
        hdvs = [v for v in frame["vehicles"] if not v["av"]]
        drawn_av = sorted((round(float(x), 3), int(y)) for x, y in drawer.av.get_offsets())
        drawn_hdv = sorted((round(float(x), 3), int(y)) for x, y in drawer.hdv.get_offsets())
        assert drawn_av == _positions(avs) and drawn_hdv == _positions(hdvs)
        assert len(drawn_av) + len(drawn_hdv) == len(frame["vehicles"])
        assert f"{len(avs)} AVs, {len(hdvs)} HDVs" in drawer.title.get_text()
    plt.close(fig)
    # positions move forward between frames for every vehicle seen twice (nobody reverses)
    for a, b in zip(trace.frames, trace.frames[1:]):
        before = {v["id"]: v["x_m"] for v in a["vehicles"]}
        assert all(v["x_m"] >= before[v["id"]] - 1e-6 for v in b["vehicles"] if v["id"] in before)
    gif = write_animation(trace, tmp_path / "ep.gif", fps=8)
    from PIL import Image

    assert Image.open(gif).n_frames == len(trace.frames)
    png = write_time_space(trace, tmp_path / "ts.png")
    assert png.stat().st_size > 5000


def test_collisions_are_recorded_where_they_happened_and_stay_marked(small, tmp_path):
    cfg = build_env_config(None, {**load_preset("3lane"), **small, "density_vph": 1600.0})
    trace = record_episode(AlwaysAccelerate(), cfg, seed=0, method="accelerate")
    assert trace.collisions and all(trace.exits[c["agent"]] == "collided" for c in trace.collisions)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    drawer = FrameDrawer(trace, ax)
    first = min(c["frame"] for c in trace.collisions)
    drawer.draw(first - 1)
    assert len(drawer.crash.get_offsets()) == 0
    drawer.draw(len(trace.frames) - 1)
    marks = sorted((round(float(x), 3), int(y)) for x, y in drawer.crash.get_offsets())
    assert marks == sorted((c["x_m"], c["lane"]) for c in trace.collisions)
    # the crossed AV was on the road at that place in the frame before the collision
    for c in trace.collisions:
        seen = {v["id"]: (v["x_m"], v["lane"]) for v in trace.frames[c["frame"] - 1]["vehicles"]}
        assert seen[c["agent"]] == (c["x_m"], c["lane"])
    plt.close(fig)


def test_uamp_frames_carry_each_avs_epsilon_and_the_cli_writes_the_files(small, tmp_path):
    from uamp.algos.augment import augmented_obs_dim
    from uamp.algos.checkpoint import save_checkpoint
    from uamp.algos.ppo import PPOConfig, PPOLearner
    from uamp.algos.variants import VARIANTS
    from uamp.config import to_dict
    from uamp.env import features as F

    cfg = build_env_config(None, {**load_preset("3lane"), **small})
    sc = cfg.scenario
    learner = PPOLearner(VARIANTS["uamp"], augmented_obs_dim("intent", cfg),
                         F.state_dim(sc.num_avs, sc.lanes, sc.length_m), 5, PPOConfig(hidden=(16, 16)))
    ckpt = save_checkpoint(tmp_path / "u.pt", learner, method="uamp", env_config=to_dict(cfg), iteration=0,
                           agent_steps=0)
    result = CliRunner().invoke(app, ["render", "-m", "uamp", "--checkpoint", str(ckpt), "--length-m", "300",
                                      "--num-avs", "3", "--seed", "2", "--out", str(tmp_path / "r")])
    assert result.exit_code == 0, result.output
    data = json.loads((tmp_path / "r" / "trace.json").read_text())
    eps = [v["eps"] for f in data["frames"] for v in f["vehicles"] if v["av"] and "eps" in v]
    assert len(eps) > 10 and all(0.0 <= e <= 1.0 for e in eps) and np.mean(eps) > 0.0
    for name in ("episode.gif", "time_space.png", "time_space.pdf"):
        assert (tmp_path / "r" / name).stat().st_size > 1000


def test_render_refuses_bad_requests_without_writing(tmp_path):
    result = CliRunner().invoke(app, ["render", "-m", "mvcm", "--format", "avi", "--out", str(tmp_path / "r")])
    assert result.exit_code == 2 and "invalid --format='avi': gif or mp4" in " ".join(result.output.split())
    result = CliRunner().invoke(app, ["render", "-m", "uamp", "--out", str(tmp_path / "r")])
    assert result.exit_code == 2 and "give a trained --checkpoint" in " ".join(result.output.split())
    assert not (tmp_path / "r").exists()
    with pytest.raises(RenderError, match="unknown animation format '.webm'"):
        write_animation(None, tmp_path / "x.webm")


def test_gui_needs_a_display(tmp_path, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    result = CliRunner().invoke(app, ["render", "-m", "mvcm", "--gui", "--out", str(tmp_path / "r")])
    assert result.exit_code == 2 and "a display (DISPLAY is not set)" in " ".join(result.output.split())
    assert not (tmp_path / "r").exists()
