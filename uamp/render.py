"""Episode rendering: a top-view animation and a time-space diagram of one episode.

:func:`record_episode` plays one episode with any policy and keeps, at every
decision point, every vehicle on the road (id, position, lane, speed, AV or
HDV and its driving style), each AV's uncertainty radius ε when the method
runs the intent predictor, and the AV collisions of the interval that
follows. :class:`FrameDrawer` draws one such frame (AVs as triangles labelled
with ε, HDVs as squares coloured by style, collisions as red crosses that
stay), :func:`write_animation` turns the frames into a GIF (Pillow) or MP4
(ffmpeg), and :func:`write_time_space` plots every vehicle's position over
time. Lanes are drawn apart for legibility: the y axis is the lane index, not
metres.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from uamp.algos.augment import PredictedIntents
from uamp.algos.ucvl import UCVLContext, step_epsilon
from uamp.atomic import jsonable, write_atomic
from uamp.config import EnvConfig, build_env_config
from uamp.env import HighwayEnv

STYLE_COLORS = {"aggressive": "#d62728", "normal": "#7f7f7f", "cautious": "#2ca02c"}
AV_COLOR = "#1f77b4"


@dataclass
class EpisodeTrace:
    """What :func:`record_episode` kept; ``frames[i]`` is decision point i."""

    method: str
    seed: int
    length_m: float
    lanes: int
    frames: list[dict[str, Any]] = field(default_factory=list)
    collisions: list[dict[str, Any]] = field(default_factory=list)
    """AV collisions: agent, time_s, x_m, lane, frame (the first frame that shows it)"""
    exits: dict[str, str] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {"method": self.method, "seed": self.seed, "length_m": self.length_m, "lanes": self.lanes,
                "frames": self.frames, "collisions": self.collisions, "exits": self.exits}


FPS = 4
"""animation frames (decisions) per second"""


class _EpsilonProbe:
    """Set as a LearnedPolicy's ``tracer``: keeps the latest ε of each AV that decided."""

    def __init__(self, env_config: EnvConfig) -> None:
        self.env_config = env_config
        self.eps: dict[str, float] = {}

    def begin_episode(self) -> None:
        self.eps = {}

    def record(self, policy, agents, obs, infos, actions) -> None:
        aug = policy.augmenter
        if not isinstance(aug, PredictedIntents):
            return
        ctx = UCVLContext.for_env(self.env_config, samples=1, alpha_per_m=policy.learner.config.uncertainty_alpha_per_m,
                                  append_intents=False)
        eps = step_epsilon(obs[:, :obs.shape[1] - aug.extra_dim], aug.last_probs, ctx)
        self.eps = {a: float(e) for a, e in zip(agents, eps)}


def record_episode(policy, env_config: EnvConfig, *, seed: int, method: str = "") -> EpisodeTrace:
    """Play one episode of traffic seed ``seed`` and keep every decision point."""
    config = build_env_config(env_config, dict(getattr(policy, "env_overrides", {})))
    probe = None
    if hasattr(policy, "tracer"):
        probe = _EpsilonProbe(config)
        policy.tracer = probe
    sc = config.scenario
    trace = EpisodeTrace(method, seed, sc.length_m, sc.lanes)
    env = HighwayEnv(config, seed=seed)
    try:
        obs, infos = env.reset(seed=seed)
        policy.reset()
        while True:
            view = env.road_view()
            frame = {"time_s": round(float(view["time_s"]), 3), "vehicles": [
                {"id": vid, "x_m": round(float(x), 3), "lane": int(lane), "speed_mps": round(float(v), 3),
                 "av": bool(av), "style": style}
                for vid, x, lane, v, av, style in zip(view["ids"], view["x_m"], view["lane"], view["speed_mps"],
                                                      view["is_av"], view["style"])]}
            trace.frames.append(frame)
            if not env.agents:
                break
            acting = list(env.agents)
            actions = policy.act({a: obs[a] for a in acting}, {a: infos[a] for a in acting})
            for veh in frame["vehicles"]:
                if probe is not None and veh["id"] in probe.eps:
                    veh["eps"] = round(probe.eps[veh["id"]], 4)
            where = {veh["id"]: veh for veh in frame["vehicles"]}
            obs, _, _, _, infos = env.step(actions)
            for a in acting:
                exit_ = infos[a].get("exit")
                if exit_:
                    trace.exits[a] = exit_
                if exit_ == "collided":
                    last = where.get(a, {"x_m": float(infos[a].get("x_m", 0.0)), "lane": int(infos[a].get("lane", 0))})
                    trace.collisions.append({"agent": a, "time_s": round(float(env.sim_time_s), 3),
                                             "x_m": last["x_m"], "lane": last["lane"],
                                             "frame": len(trace.frames)})
    finally:
        env.close()
        if probe is not None:
            policy.tracer = None
    return trace


class FrameDrawer:
    """Draws frame i of a trace on one matplotlib axes; the artists stay and are updated."""

    def __init__(self, trace: EpisodeTrace, ax) -> None:
        self.trace = trace
        self.ax = ax
        ax.set_xlim(-5, trace.length_m + 5)
        ax.set_ylim(-0.7, trace.lanes - 0.3)
        for lane in range(trace.lanes + 1):
            ax.axhline(lane - 0.5, color="#bbbbbb", lw=0.8, ls="-" if lane in (0, trace.lanes) else "--")
        ax.set_yticks(range(trace.lanes), [f"lane {i}" for i in range(trace.lanes)])
        ax.set_xlabel("position along the road [m]")
        self.hdv = ax.scatter([], [], marker="s", s=36, edgecolors="k", linewidths=0.3, zorder=3)
        self.av = ax.scatter([], [], marker=">", s=70, color=AV_COLOR, edgecolors="k", linewidths=0.5, zorder=4)
        self.crash = ax.scatter([], [], marker="X", s=140, color="red", zorder=5)
        self.labels: list[Any] = []
        self.title = ax.set_title("")
        from matplotlib.lines import Line2D

        handles = [Line2D([], [], marker=">", ls="", color=AV_COLOR, label="AV (label: ε)")]
        handles += [Line2D([], [], marker="s", ls="", color=c, label=f"HDV {s}") for s, c in STYLE_COLORS.items()]
        handles.append(Line2D([], [], marker="X", ls="", color="red", label="collision"))
        ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.35), ncol=5, fontsize=7, frameon=False)

    def draw(self, i: int) -> list[Any]:
        frame = self.trace.frames[i]
        vehicles = frame["vehicles"]
        avs = [v for v in vehicles if v["av"]]
        hdvs = [v for v in vehicles if not v["av"]]
        self.av.set_offsets(np.array([[v["x_m"], v["lane"]] for v in avs]).reshape(-1, 2))
        self.hdv.set_offsets(np.array([[v["x_m"], v["lane"]] for v in hdvs]).reshape(-1, 2))
        self.hdv.set_facecolors([STYLE_COLORS.get(v["style"], "#7f7f7f") for v in hdvs] or "none")
        crashes = [c for c in self.trace.collisions if c["frame"] <= i]
        self.crash.set_offsets(np.array([[c["x_m"], c["lane"]] for c in crashes]).reshape(-1, 2))
        for label in self.labels:
            label.remove()
        self.labels = [self.ax.text(v["x_m"], v["lane"] + 0.28, f"ε={v['eps']:.2f}", fontsize=6, ha="center",
                                    color=AV_COLOR) for v in avs if "eps" in v]
        self.title.set_text(f"{self.trace.method} — t = {frame['time_s']:.0f} s — {len(avs)} AVs, {len(hdvs)} HDVs"
                            + (f" — {len(crashes)} collision(s)" if crashes else ""))
        return [self.av, self.hdv, self.crash, self.title, *self.labels]


def write_animation(trace: EpisodeTrace, path: Path, *, fps: int = FPS) -> Path:
    """The frames as a GIF (by suffix .gif, Pillow) or MP4 (.mp4, needs ffmpeg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import animation

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".gif":
        writer = animation.PillowWriter(fps=fps)
    elif suffix == ".mp4":
        if not animation.writers.is_available("ffmpeg"):
            raise RenderError("an .mp4 needs ffmpeg on the PATH; write a .gif instead (no extra dependency)")
        writer = animation.FFMpegWriter(fps=fps)
    else:
        raise RenderError(f"unknown animation format {path.suffix!r}: .gif or .mp4")
    fig, ax = plt.subplots(figsize=(12, 1.2 + 0.45 * trace.lanes))
    fig.subplots_adjust(bottom=0.4)
    drawer = FrameDrawer(trace, ax)
    anim = animation.FuncAnimation(fig, drawer.draw, frames=len(trace.frames), blit=False)
    write_atomic(path, lambda tmp: anim.save(str(tmp), writer=writer))  # the temporary name keeps the suffix
    plt.close(fig)
    return path


def write_time_space(trace: EpisodeTrace, path: Path) -> Path:
    """Position over time of every vehicle (AVs thick, HDVs by style), collisions marked; PNG or PDF."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tracks: dict[str, tuple[list[float], list[float], dict[str, Any]]] = {}
    for frame in trace.frames:
        for v in frame["vehicles"]:
            t, x, meta = tracks.setdefault(v["id"], ([], [], v))
            t.append(frame["time_s"])
            x.append(v["x_m"])
    fig, ax = plt.subplots(figsize=(8, 5))
    for _vid, (t, x, meta) in tracks.items():
        if meta["av"]:
            ax.plot(t, x, color=AV_COLOR, lw=1.6, zorder=3)
        else:
            ax.plot(t, x, color=STYLE_COLORS.get(meta["style"], "#7f7f7f"), lw=0.6, alpha=0.7)
    for c in trace.collisions:
        ax.scatter([c["time_s"]], [c["x_m"]], marker="X", s=90, color="red", zorder=5)
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color=AV_COLOR, lw=1.6, label="AV")]
    handles += [Line2D([], [], color=c, lw=0.8, label=f"HDV {s}") for s, c in STYLE_COLORS.items()]
    handles.append(Line2D([], [], marker="X", ls="", color="red", label="collision"))
    ax.legend(handles=handles, fontsize=8, loc="upper left")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position along the road [m]")
    ax.set_title(f"time-space diagram: {trace.method}, traffic seed {trace.seed}")
    ax.grid(alpha=0.3)
    path = Path(path)
    write_atomic(path, lambda tmp: fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", dpi=130,
                                               bbox_inches="tight"))
    plt.close(fig)
    return path


def write_trace(trace: EpisodeTrace, path: Path) -> Path:
    return write_atomic(Path(path), lambda tmp: tmp.write_text(json.dumps(jsonable(trace.to_json()))))


class RenderError(ValueError):
    """A rendering request that cannot be met, and why."""
