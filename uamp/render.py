"""Episode rendering: a top-view animation and a time-space diagram of one episode.

:func:`record_episode` plays one episode with any policy and keeps, at every
decision point, every vehicle on the road (id, position, lane, speed, AV or
HDV and its driving style), each AV's uncertainty radius ε when the method
runs the intent predictor, and the AV collisions of the interval that
follows. :class:`FrameDrawer` draws one such frame (AVs as triangles labelled
with ε, labels placed so that none overlaps another, HDVs as squares coloured
by style, collisions as red crosses that stay; the legend names the ε label
only for a method that has ε), :func:`write_animation` turns
the frames into a GIF (Pillow) or MP4 (the ffmpeg that the imageio-ffmpeg
package ships), and :func:`write_time_space` plots every vehicle's position
over time, one panel per lane, so that a lane change shows as a track moving
from one panel to another. Lanes are drawn apart for legibility: the y axis
of the top view is the lane index, not metres. :func:`write_video` writes the
env's own ``render_mode="rgb_array"`` frames as an MP4.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import imageio_ffmpeg
import numpy as np

from uamp.algos.augment import PredictedIntents
from uamp.algos.ucvl import UCVLContext, step_epsilon
from uamp.atomic import jsonable, write_atomic
from uamp.config import EnvConfig, build_env_config
from uamp.env import HighwayEnv
from uamp.env.frames import AV_RGB, STYLE_RGB


def _hex(rgb: tuple[int, int, int]) -> str:
    return "#{:02x}{:02x}{:02x}".format(*rgb)


STYLE_COLORS = {style: _hex(rgb) for style, rgb in STYLE_RGB.items()}
"""the env's palette (``render_mode="rgb_array"``), so that every picture of a run agrees"""
AV_COLOR = _hex(AV_RGB)
LABEL_FONTSIZE = 8
"""ε labels [pt]: legible at the animation's size"""
LABEL_OFFSETS = (0.3, -0.3)
"""where an ε label may go, in lanes from its AV: above it, else below it"""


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

    @property
    def has_epsilon(self) -> bool:
        """Whether an AV of some frame carries its ε (the method runs the intent predictor), so that the
        frames draw ε labels."""
        return any("eps" in v for f in self.frames for v in f["vehicles"] if v["av"])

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
        self.hidden_labels = 0
        """ε labels of the last frame drawn that found no free place (counted in the title)"""
        self.title = ax.set_title("")
        from matplotlib.lines import Line2D

        av_label = "AV (label: ε)" if trace.has_epsilon else "AV"
        handles = [Line2D([], [], marker=">", ls="", color=AV_COLOR, label=av_label)]
        handles += [Line2D([], [], marker="s", ls="", color=c, label=f"HDV {s}") for s, c in STYLE_COLORS.items()]
        handles.append(Line2D([], [], marker="X", ls="", color="red", label="collision"))
        ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.3), ncol=5, fontsize=8, frameon=False)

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
        self._label(sorted((v for v in avs if "eps" in v), key=lambda v: (v["lane"], v["x_m"])))
        hidden = f" — ε of {self.hidden_labels} AV(s) not shown (no room)" if self.hidden_labels else ""
        self.title.set_text(f"{self.trace.method} — t = {frame['time_s']:.0f} s — {len(avs)} AVs, {len(hdvs)} HDVs"
                            + (f" — {len(crashes)} collision(s)" if crashes else "") + hidden)
        return [self.av, self.hdv, self.crash, self.title, *self.labels]

    def _label(self, avs: list[dict[str, Any]]) -> None:
        """One ε label per AV, above it or else below it, wherever it overlaps no label placed
        before; a label with no such place is left out and counted in ``hidden_labels``."""
        for label in self.labels:
            label.remove()
        self.labels, self.hidden_labels = [], 0
        renderer = self.ax.figure.canvas.get_renderer()
        taken = []
        for v in avs:
            for dy in LABEL_OFFSETS:
                text = self.ax.text(v["x_m"], v["lane"] + dy, f"ε={v['eps']:.2f}", fontsize=LABEL_FONTSIZE,
                                    ha="center", va="center", color=AV_COLOR, zorder=6)
                box = text.get_window_extent(renderer).expanded(1.1, 1.1)
                if not any(box.overlaps(other) for other in taken):
                    taken.append(box)
                    self.labels.append(text)
                    break
                text.remove()
            else:
                self.hidden_labels += 1


def write_animation(trace: EpisodeTrace, path: Path, *, fps: int = FPS) -> Path:
    """The frames as a GIF (by suffix .gif, Pillow) or MP4 (.mp4, the imageio-ffmpeg package's ffmpeg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import animation

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".gif":
        writer = animation.PillowWriter(fps=fps)
    elif suffix == ".mp4":
        # the binary of a pip package, not a system ffmpeg; yuv420p plays everywhere
        matplotlib.rcParams["animation.ffmpeg_path"] = imageio_ffmpeg.get_ffmpeg_exe()
        writer = animation.FFMpegWriter(fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p"])
    else:
        raise RenderError(f"unknown animation format {path.suffix!r}: .gif or .mp4")
    fig, drawer = animation_figure(trace)
    anim = animation.FuncAnimation(fig, drawer.draw, frames=len(trace.frames), blit=False)
    write_atomic(path, lambda tmp: anim.save(str(tmp), writer=writer))  # the temporary name keeps the suffix
    plt.close(fig)
    return path


def animation_figure(trace: EpisodeTrace) -> tuple[Any, FrameDrawer]:
    """The figure every animation frame is drawn on (0.8 inch per lane: room for two rows of ε
    labels) and its drawer."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # whole inches and tenths at the default 100 dpi: even pixel sizes, as H.264 needs
    fig, ax = plt.subplots(figsize=(12, 1.6 + 0.8 * trace.lanes))
    fig.subplots_adjust(bottom=0.25 + 0.15 / trace.lanes, top=0.88)
    return fig, FrameDrawer(trace, ax)


def write_video(frames: Sequence[np.ndarray], path: Path, *, fps: float) -> Path:
    """H×W×3 uint8 frames (the env's ``render()`` in ``rgb_array`` mode) as an MP4, through imageio-ffmpeg."""
    if not frames:
        raise RenderError("no frames to write: render at least one decision point")
    height, width = frames[0].shape[:2]

    def write(tmp: Path) -> None:
        out = imageio_ffmpeg.write_frames(str(tmp), (width, height), fps=fps, codec="libx264",
                                          pix_fmt_out="yuv420p", macro_block_size=1, ffmpeg_log_level="error")
        out.send(None)  # start the encoder
        for f in frames:
            out.send(np.ascontiguousarray(f, dtype=np.uint8))
        out.close()

    return write_atomic(Path(path), write)


def write_time_space(trace: EpisodeTrace, path: Path) -> Path:
    """Position over time of every vehicle, one panel per lane (the top one the leftmost lane, as in the
    top view): a vehicle's track ends in one panel and goes on in another where it changed lanes, the
    point where it entered a lane marked. AVs thick, HDVs by style, collisions crossed; PNG or PDF."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lanes = trace.lanes
    fig, grid = plt.subplots(lanes, 1, figsize=(8, 1.0 + 1.7 * lanes), sharex=True, sharey=True, squeeze=False)
    panel = {k: grid[lanes - 1 - k][0] for k in range(lanes)}
    for k, ax in panel.items():
        ax.set_title(f"lane {k}" + (" (rightmost)" if k == 0 else " (leftmost)" if k == lanes - 1 else ""),
                     fontsize=9, loc="left")
        ax.set_ylabel("position [m]")
        ax.set_ylim(0, trace.length_m)
        ax.grid(alpha=0.3)
    entries: dict[int, list[tuple[float, float, str]]] = {k: [] for k in range(lanes)}
    for vid, points in _tracks(trace).items():
        av, style = points[0][3], points[0][4]
        color = AV_COLOR if av else STYLE_COLORS.get(style, "#7f7f7f")
        runs: list[list[tuple[float, float, int]]] = []
        for t, x, lane, _, _ in points:
            if not runs or runs[-1][-1][2] != lane:
                runs.append([])
            runs[-1].append((t, x, lane))
        for j, run in enumerate(runs):
            lane = run[0][2]
            line, = panel[lane].plot([p[0] for p in run], [p[1] for p in run], color=color,
                                     lw=1.6 if av else 0.6, alpha=1.0 if av else 0.7, zorder=3 if av else 2)
            line.set_gid(f"track {vid}")
            if j > 0:  # entered this lane by a lane change
                entries[lane].append((run[0][0], run[0][1], color))
    for k, points in entries.items():
        if points:
            dots = panel[k].scatter([p[0] for p in points], [p[1] for p in points], s=9, marker="o",
                                    c=[p[2] for p in points], edgecolors="k", linewidths=0.3, zorder=4)
            dots.set_gid("lane changes")
    for c in trace.collisions:
        panel[c["lane"]].scatter([c["time_s"]], [c["x_m"]], marker="X", s=90, color="red", zorder=5)
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color=AV_COLOR, lw=1.6, label="AV")]
    handles += [Line2D([], [], color=c, lw=0.8, label=f"HDV {s}") for s, c in STYLE_COLORS.items()]
    handles.append(Line2D([], [], marker="o", ls="", markersize=4, color="#555555", label="entered by a lane change"))
    handles.append(Line2D([], [], marker="X", ls="", color="red", label="collision"))
    grid[-1][0].set_xlabel("time [s]")
    fig.suptitle(f"time-space diagram: {trace.method}, traffic seed {trace.seed}", fontsize=10)
    fig.tight_layout()
    # below the panels, outside them: it covers no track (savefig's tight box takes it in)
    fig.legend(handles=handles, fontsize=8, loc="upper center", ncol=len(handles), frameon=False,
               bbox_to_anchor=(0.5, 0.0))
    path = Path(path)
    write_atomic(path, lambda tmp: fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", dpi=130,
                                               bbox_inches="tight"))
    plt.close(fig)
    return path


def _tracks(trace: EpisodeTrace) -> dict[str, list[tuple[float, float, int, bool, str]]]:
    """Per vehicle, (time [s], position [m], lane, AV, style) at every decision point it was on the road."""
    tracks: dict[str, list[tuple[float, float, int, bool, str]]] = {}
    for frame in trace.frames:
        for v in frame["vehicles"]:
            tracks.setdefault(v["id"], []).append((frame["time_s"], v["x_m"], v["lane"], v["av"], v["style"]))
    return tracks


def write_trace(trace: EpisodeTrace, path: Path) -> Path:
    return write_atomic(Path(path), lambda tmp: tmp.write_text(json.dumps(jsonable(trace.to_json()))))


class RenderError(ValueError):
    """A rendering request that cannot be met, and why."""
