"""Rendering: the animation's frames show exactly the recorded vehicles; collisions are marked."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from uamp.algos.rule_based import RULE_BASED
from uamp.cli import app
from uamp.config import build_env_config
from uamp.env import HighwayEnv
from uamp.render import (EpisodeTrace, FrameDrawer, RenderError, animation_figure, record_episode,
                         write_animation, write_time_space, write_video)
from uamp.scenarios import load_preset


class AlwaysAccelerate:
    env_overrides: dict = {}

    def reset(self) -> None:
        pass

    def act(self, observations, infos):
        return {a: 1 for a in observations}


class Wander:
    """Keeps its lane mostly, changes lanes often enough for every panel to see some."""

    env_overrides: dict = {}

    def __init__(self) -> None:
        self.rng = np.random.default_rng(0)

    def reset(self) -> None:
        pass

    def act(self, observations, infos):
        return {a: int(self.rng.choice(5, p=[0.6, 0.1, 0.1, 0.1, 0.1])) for a in observations}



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
    from uamp.algos.checkpoint import save_checkpoint
    from uamp.algos.ppo import PPOConfig, PPOLearner
    from uamp.algos.variants import VARIANTS
    from uamp.config import to_dict

    cfg = build_env_config(None, {**load_preset("3lane"), **small})
    learner = PPOLearner.for_env(VARIANTS["uamp"], cfg, PPOConfig(hidden=(16, 16)))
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


def test_the_time_space_diagram_has_one_panel_per_lane_holding_exactly_that_lanes_positions(small, tmp_path,
                                                                                        saved_figures):
    cfg = build_env_config(None, {**load_preset("3lane"), **small, "num_avs": 6})
    trace = record_episode(Wander(), cfg, seed=1, method="wander")
    saved = saved_figures
    write_time_space(trace, tmp_path / "ts.png")
    fig = saved[-1]
    panels = {int(ax.get_title(loc="left").split()[1]): ax for ax in fig.axes}
    assert sorted(panels) == [0, 1, 2] and len(fig.axes) == 3
    # lane 2 (the leftmost) on top, lane 0 at the bottom, as in the top view
    assert [ax.get_position().y0 for ax in (panels[0], panels[1], panels[2])] == \
        sorted(ax.get_position().y0 for ax in fig.axes)
    for lane, ax in panels.items():
        on_lane = sorted((f["time_s"], v["x_m"]) for f in trace.frames for v in f["vehicles"] if v["lane"] == lane)
        drawn = sorted((float(t), float(x)) for line in ax.get_lines() if (line.get_gid() or "").startswith("track")
                       for t, x in line.get_xydata())
        assert drawn == on_lane
        # every entry into this lane by a lane change is marked where it happened
        entered = sorted((b["time_s"], v["x_m"]) for a, b in zip(trace.frames, trace.frames[1:])
                         for v in b["vehicles"] if v["lane"] == lane
                         for u in a["vehicles"] if u["id"] == v["id"] and u["lane"] != lane)
        dots = [c for c in ax.collections if c.get_gid() == "lane changes"]
        marked = sorted((float(t), float(x)) for c in dots for t, x in c.get_offsets())
        assert marked == entered
    assert sum(len(c.get_offsets()) for ax in fig.axes for c in ax.collections if c.get_gid() == "lane changes") > 5


def test_epsilon_labels_are_legible_and_never_overlap_even_in_a_platoon():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    platoon = [{"id": f"av_{i}", "x_m": 100.0 + 8 * i, "lane": 1, "speed_mps": 20.0, "av": True, "style": "",
                "eps": 0.1 * i} for i in range(6)]  # six AVs with 3 m gaps: far closer than a label is wide
    alone = {"id": "av_9", "x_m": 600.0, "lane": 0, "speed_mps": 20.0, "av": True, "style": "", "eps": 0.42}
    trace = EpisodeTrace("platoon", 0, 1000.0, 3, frames=[{"time_s": 0.0, "vehicles": platoon + [alone]}])
    fig, drawer = animation_figure(trace)
    drawer.draw(0)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    boxes = [t.get_window_extent(renderer) for t in drawer.labels]
    assert all(t.get_fontsize() >= 8 for t in drawer.labels)
    assert not any(a.overlaps(b) for i, a in enumerate(boxes) for b in boxes[i + 1:])
    # each label is the ε of the AV it stands by, in its lane's band, and every other AV is counted
    for t in drawer.labels:
        x, y = t.get_position()
        av = next(v for v in platoon + [alone] if v["x_m"] == x)
        assert t.get_text() == f"ε={av['eps']:.2f}" and abs(y - av["lane"]) < 0.5
    assert "ε=0.42" in [t.get_text() for t in drawer.labels]
    assert len(drawer.labels) + drawer.hidden_labels == 7 and len(drawer.labels) >= 3
    assert f"ε of {drawer.hidden_labels} AV(s) not shown" in drawer.title.get_text()
    plt.close(fig)


def test_mp4s_come_from_the_pip_packages_ffmpeg_with_one_picture_per_frame(small, tmp_path, monkeypatch):
    import imageio_ffmpeg

    cfg = build_env_config(None, {**load_preset("2lane"), **small})
    env = HighwayEnv(cfg, seed=0, render_mode="rgb_array")
    frames = []
    try:
        env.reset(seed=0)
        while env.agents and len(frames) < 12:
            frames.append(env.render())
            env.step({a: 0 for a in env.agents})
    finally:
        env.close()
    monkeypatch.setenv("PATH", "")  # no system ffmpeg to fall back on
    video = write_video(frames, tmp_path / "env.mp4", fps=env.metadata["render_fps"])
    reader = imageio_ffmpeg.read_frames(str(video))
    meta = reader.__next__()
    back = [np.frombuffer(b, dtype=np.uint8).reshape(meta["size"][1], meta["size"][0], 3) for b in reader]
    assert len(back) == len(frames) and back[0].shape == frames[0].shape
    assert max(np.abs(a.astype(int) - b.astype(int)).mean() for a, b in zip(frames, back)) < 8.0  # lossy, close
    trace = EpisodeTrace("x", 0, 300.0, 2, frames=[{"time_s": float(t), "vehicles": [
        {"id": "av_0", "x_m": 10.0 * t, "lane": t % 2, "speed_mps": 10.0, "av": True, "style": ""}]} for t in range(7)])
    mp4 = write_animation(trace, tmp_path / "ep.mp4", fps=4)
    assert imageio_ffmpeg.count_frames_and_secs(str(mp4))[0] == 7


def test_the_legend_names_the_epsilon_label_only_for_a_method_that_draws_epsilon():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    av = {"id": "av_0", "x_m": 100.0, "lane": 0, "speed_mps": 20.0, "av": True, "style": ""}
    hdv = {"id": "hdv_0", "x_m": 150.0, "lane": 1, "speed_mps": 20.0, "av": False, "style": "normal"}
    for method, eps, expected in (("MVCM", {}, "AV"), ("UAMP", {"eps": 0.2}, "AV (label: ε)")):
        trace = EpisodeTrace(method, 0, 300.0, 2, frames=[{"time_s": 0.0, "vehicles": [{**av, **eps}, hdv]}])
        fig, drawer = animation_figure(trace)
        drawer.draw(0)
        texts = [t.get_text() for t in drawer.ax.get_legend().get_texts()]
        assert texts[0] == expected and [t for t in texts if "ε" in t] == ([expected] if eps else [])
        assert [t.get_text() for t in drawer.labels] == (["ε=0.20"] if eps else [])
        plt.close(fig)
