"""Scenario files (network, vehicle types) built with SUMO's own tools, cached by content,
and the per-seed traffic demand.

The network and the vehicle types depend only on the scenario's static fields,
so they are built once with ``netconvert`` into a folder named by the hash of
their content and reused. The folder's ``scenario.json`` holds the SHA-256 of
each file as written: a cached file that no longer matches (truncated by a full
disk, edited by hand) is rebuilt, not handed to SUMO, which would only say
"Process Error". The demand (who departs when, on which lane, in
which style, and which vehicles are AVs) depends on the traffic seed; it is a
pure function, inserted through the simulation API so that the env never
writes files. :func:`write_routes` writes the same demand as a ``.rou.xml``
that SUMO runs on its own beside the network (vehicle types included), for
inspection or for running SUMO by hand.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import subprocess
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from uamp.atomic import names_path, write_atomic
from uamp.config import STYLES, ScenarioConfig, check_seed
from uamp.scenarios.styles import AV_VTYPE_ID, DRIVING_STYLES, av_vtype_attributes
from uamp.sumo_install import sumo_binary, sumo_environ, sumo_version

EDGE_ID = "highway"
ROUTE_ID = "highway_route"
LANE_WIDTH_M = 3.2
"""lane width written into the network [m]; lateral offsets in observations use it"""
_BUILDER_VERSION = 3
"""bump when the files this module writes change, so that caches are rebuilt"""
MANIFEST = "scenario.json"
"""the cache folder's record of what was built, with the digest of every file SUMO reads"""
_FILES = ("highway.net.xml", "vtypes.add.xml")
"""the built files SUMO reads, whose digests the manifest keeps"""


@dataclass(frozen=True)
class BuiltScenario:
    """Files of a built scenario."""

    config: ScenarioConfig
    folder: Path
    net_file: Path
    vtypes_file: Path
    content_hash: str


@dataclass(frozen=True)
class Departure:
    """One vehicle of the demand."""

    veh_id: str
    depart_s: float
    lane: int
    vtype: str
    style: str
    """driving style, or 'av'"""

    @property
    def is_av(self) -> bool:
        return self.style == "av"


def cache_root() -> Path:
    """Folder of built scenarios: $UAMP_CACHE_DIR, else ~/.cache/uamp."""
    root = os.environ.get("UAMP_CACHE_DIR")
    if root:
        return Path(root)
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "uamp"


def _indent(elem: ET.Element) -> ET.Element:
    ET.indent(elem, space="  ")
    return elem


def _nodes_xml(cfg: ScenarioConfig) -> ET.Element:
    nodes = ET.Element("nodes")
    ET.SubElement(nodes, "node", id="entry", x="0", y="0")
    ET.SubElement(nodes, "node", id="goal", x=f"{cfg.length_m:g}", y="0")
    return _indent(nodes)


def _edges_xml(cfg: ScenarioConfig) -> ET.Element:
    edges = ET.Element("edges")
    ET.SubElement(edges, "edge", id=EDGE_ID, attrib={
        "from": "entry", "to": "goal", "numLanes": str(cfg.lanes),
        "speed": f"{cfg.speed_limit_mps:g}", "width": f"{LANE_WIDTH_M:g}", "priority": "1"})
    return _indent(edges)


def _vtypes_xml(cfg: ScenarioConfig) -> ET.Element:
    add = ET.Element("additional")
    for style in STYLES:
        ET.SubElement(add, "vType", attrib=DRIVING_STYLES[style].vtype_attributes(
            speed_factor=cfg.hdv_speed_factor, speed_dev=cfg.hdv_speed_dev))
    ET.SubElement(add, "vType", attrib=av_vtype_attributes(cfg.speed_limit_mps, cfg.lane_change_duration_s, LANE_WIDTH_M))
    ET.SubElement(add, "route", id=ROUTE_ID, edges=EDGE_ID)
    return _indent(add)


def _xml_bytes(elem: ET.Element) -> bytes:
    return ET.tostring(elem, encoding="utf-8", xml_declaration=True)


def scenario_hash(cfg: ScenarioConfig) -> str:
    """Hash of everything the built files depend on."""
    content = b"".join(_xml_bytes(e) for e in (_nodes_xml(cfg), _edges_xml(cfg), _vtypes_xml(cfg)))
    content += f"builder={_BUILDER_VERSION};sumo={sumo_version()}".encode()
    return hashlib.sha256(content).hexdigest()[:16]


def build_scenario(cfg: ScenarioConfig, cache_dir: Path | None = None) -> BuiltScenario:
    """Build (or reuse) the network and vehicle types of ``cfg``.

    Files appear atomically: they are written to a temporary folder that is
    renamed into place only once netconvert succeeded, so an interrupted build
    leaves nothing half-written behind.
    """
    root = Path(cache_dir) if cache_dir is not None else cache_root()
    digest = scenario_hash(cfg)
    folder = root / "scenarios" / digest
    built = BuiltScenario(cfg, folder, folder / "highway.net.xml", folder / "vtypes.add.xml", digest)
    if _intact(built):
        return built
    with names_path(folder, " (the scenario cache: set UAMP_CACHE_DIR to a folder that can be written)"):
        _build(built)
    return built


def _build(built: BuiltScenario) -> None:
    """Write the files of ``built`` into a temporary folder beside its cache folder, then install it."""
    cfg, folder, digest = built.config, built.folder, built.content_hash
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{digest}-", dir=folder.parent))
    try:
        (tmp / "highway.nod.xml").write_bytes(_xml_bytes(_nodes_xml(cfg)))
        (tmp / "highway.edg.xml").write_bytes(_xml_bytes(_edges_xml(cfg)))
        (tmp / "vtypes.add.xml").write_bytes(_xml_bytes(_vtypes_xml(cfg)))
        cmd = [sumo_binary("netconvert"), "--node-files", str(tmp / "highway.nod.xml"),
               "--edge-files", str(tmp / "highway.edg.xml"), "--output-file", str(tmp / "highway.net.xml"),
               "--no-turnarounds", "true", "--no-warnings", "true", "--seed", "0"]
        result = subprocess.run(cmd, capture_output=True, text=True, env=sumo_environ(), timeout=120)
        if result.returncode != 0:
            raise RuntimeError(f"netconvert failed ({result.returncode}): {result.stderr.strip()[-2000:]}")
        (tmp / MANIFEST).write_text(json.dumps({"hash": digest, "sumo": sumo_version(),
                                                 "lanes": cfg.lanes, "length_m": cfg.length_m,
                                                 "speed_limit_mps": cfg.speed_limit_mps,
                                                 "hdv_speed_factor": cfg.hdv_speed_factor,
                                                 "hdv_speed_dev": cfg.hdv_speed_dev,
                                                 "sha256": {name: _sha256(tmp / name) for name in _FILES}},
                                                indent=2))
        _install(tmp, built)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _intact(built: BuiltScenario) -> bool:
    """Every file SUMO reads is there with the digest it was written with (a folder of an
    older uamp, whose manifest has no digests, counts as damaged and is rebuilt once)."""
    try:
        recorded = json.loads((built.folder / MANIFEST).read_text())["sha256"]
        return all(_sha256(built.folder / name) == recorded[name] for name in _FILES)
    except (OSError, ValueError, KeyError, TypeError):
        return False


def _install(tmp: Path, built: BuiltScenario) -> None:
    """Rename the freshly built ``tmp`` to the cache folder; a damaged folder there is moved
    aside and removed first."""
    folder = built.folder
    try:
        os.replace(tmp, folder)  # nothing there (or an empty folder): in one step
        return
    except OSError:
        if _intact(built):  # another process built the same content first; theirs is identical
            return
    damaged = Path(tempfile.mkdtemp(prefix=f".{folder.name}-damaged-", dir=folder.parent))
    try:
        with contextlib.suppress(FileNotFoundError):  # another process may have moved it already
            os.replace(folder, damaged / folder.name)
        try:
            os.replace(tmp, folder)
        except OSError:
            if not _intact(built):  # not another process's good build either
                raise
    finally:
        shutil.rmtree(damaged, ignore_errors=True)


def generate_demand(cfg: ScenarioConfig, seed: int) -> list[Departure]:
    """The traffic of one episode: a Poisson stream at ``density_vph`` over the
    horizon, lanes uniform, HDV styles drawn from ``style_mix``; ``num_avs`` of
    the vehicles entering in the AV window after warm-up are AVs, evenly
    spaced among them, so AVs replace part of the flow and the total demand is
    unchanged. Same ``(cfg, seed)``, same demand.
    """
    rng = np.random.default_rng(np.random.SeedSequence([check_seed("seed", seed), 0x5CE7]))
    rate_per_s = cfg.density_vph / 3600.0
    # Enough inter-arrival draws to cover the horizon with overwhelming probability.
    n_draws = int(rate_per_s * cfg.horizon_s * 1.5 + 50)
    times = np.cumsum(rng.exponential(1.0 / rate_per_s, size=n_draws))
    times = times[times < cfg.horizon_s]
    lanes = rng.integers(0, cfg.lanes, size=len(times))
    styles = rng.choice(len(STYLES), size=len(times), p=np.asarray(cfg.style_mix) / sum(cfg.style_mix))

    window_end = cfg.warmup_s + cfg.av_window_s
    in_window = np.flatnonzero((times >= cfg.warmup_s) & (times < window_end))
    if len(in_window) < cfg.num_avs:
        # An unusually thin window for this seed (the limit num_avs <= max_avs is
        # on the expected count): top it up with the departures nearest to it.
        distance = np.maximum(cfg.warmup_s - times, times - window_end).clip(min=0.0)
        nearest = np.argsort(distance, kind="stable")[: cfg.num_avs]
        in_window = np.sort(nearest)
    if len(in_window) < cfg.num_avs:
        raise ValueError(f"seed {seed}: the whole demand has only {len(in_window)} vehicles for "
                         f"{cfg.num_avs} AVs; lower num_avs or raise density_vph")
    pick = (np.arange(cfg.num_avs) + 0.5) * len(in_window) / cfg.num_avs
    av_rows = in_window[pick.astype(int)]
    av_index = {int(row): k for k, row in enumerate(av_rows)}

    demand: list[Departure] = []
    hdv = 0
    for row, (t, lane, style) in enumerate(zip(times, lanes, styles)):
        depart = round(float(t), 1)
        if row in av_index:
            demand.append(Departure(f"av_{av_index[row]}", depart, int(lane), AV_VTYPE_ID, "av"))
        else:
            name = STYLES[int(style)]
            demand.append(Departure(f"hdv_{hdv}", depart, int(lane), DRIVING_STYLES[name].vtype_id, name))
            hdv += 1
    return demand


def write_routes(cfg: ScenarioConfig, demand: list[Departure], path: Path) -> Path:
    """Write ``demand`` as a SUMO route file that runs on its own beside the network
    (``sumo -n highway.net.xml -r FILE``): the vehicle types and the route of ``cfg`` come
    first, then the vehicles. The env loads the types from the cached ``vtypes.add.xml``
    instead (and inserts the demand through the API), so the file is for sumo-gui or
    by-hand runs; loading it beside that file would define every type twice. Atomic."""
    routes = ET.Element("routes")
    routes.extend(list(_vtypes_xml(cfg)))  # vTypes and the route, as the cached vtypes.add.xml holds them
    for d in sorted(demand, key=lambda d: d.depart_s):
        ET.SubElement(routes, "vehicle", id=d.veh_id, type=d.vtype, route=ROUTE_ID,
                      depart=f"{d.depart_s:.1f}", departLane=str(d.lane), departSpeed="max")
    data = _xml_bytes(_indent(routes))
    return write_atomic(Path(path), lambda tmp: tmp.write_bytes(data))
