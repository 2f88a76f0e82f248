"""HDV driving styles and the AV vehicle type, as SUMO vType attributes.

The paper (appendix A, table 4) gives each style a driver imperfection
``sigma`` and a ``minGap``. SUMO's ``IDM`` and ``EIDM`` car-following models
ignore ``sigma`` (measured on SUMO 1.28: identical acceleration spread for
sigma 0 and 0.8, docs/design.md, "Driver imperfection: sigma"), so the styles would not differ. We
realise the paper's sigma through two of EIDM's driver-error parameters, the
errors in estimating the gap and the leader's speed:

    sigmagap = sigmaleader = sigma   (paper's sigma, unitless);  sigmaerror = 0

EIDM's third error, ``sigmaerror`` (the driver's error in its own speed), is
left at 0 on purpose: at sigma 0.8 it makes a share of EIDM vehicles crawl at
about 1.6 m/s on an empty road for minutes and rear-end each other (measured:
48 crawling vehicles in 150 s of aggressive-only traffic on 3 lanes at
1200 veh/h, none without it), which would turn every AV's record into a
record of broken human models. With this mapping the HDVs' acceleration
standard deviation is 0.80 / 0.49 / 0.28 m/s^2 for aggressive / normal /
cautious traffic (0.21 / 0.23 / 0.15 with no errors at all), measured by
``tests/scenarios`` on the same setting. ``sigma`` itself is still written so
that the vType records the paper's value. Beyond the paper, lane-change
eagerness follows the style (``lcSpeedGain``, ``lcAssertive``: aggressive
drivers change lanes for speed more readily and accept smaller gaps),
because a style that only differs in longitudinal noise barely changes the
manoeuvres an intent predictor sees.

Every style shares the scenario's desired-speed distribution
(``ScenarioConfig.hdv_speed_factor`` / ``hdv_speed_dev``, written as SUMO's
``speedFactor="normc(mean,dev,0.2,2)"``). Per-style desired speeds or other
lane-change eagerness (lcSpeedGain 0.1 to 10, lcKeepRight 0 to 10, lcAssertive 3)
did not bring MVCM closer to the paper's figures, so the presets keep these
(docs/design.md, "Operating point").
"""

from __future__ import annotations

from dataclasses import dataclass

from uamp.config import AV_LANE_CHANGE_S, SPEED_FACTOR_MAX, SPEED_FACTOR_MIN, STYLES


@dataclass(frozen=True)
class DrivingStyle:
    """One HDV driving style."""

    name: str
    sigma: float
    """paper's driver imperfection, realised through EIDM driver errors (module docstring)"""
    min_gap_m: float
    """standstill gap to the leader [m]"""
    lc_speed_gain: float
    """SUMO lcSpeedGain: eagerness to change lanes for speed (default 1)"""
    lc_assertive: float
    """SUMO lcAssertive: willingness to accept small gaps (default 1)"""

    @property
    def vtype_id(self) -> str:
        return f"hdv_{self.name}"

    def vtype_attributes(self, *, speed_factor: float, speed_dev: float) -> dict[str, str]:
        """SUMO vType attributes for this style, with the HDVs' desired-speed distribution
        (``ScenarioConfig.hdv_speed_factor`` and ``hdv_speed_dev``): each vehicle draws its
        speed factor from normal(``speed_factor``, ``speed_dev``) redrawn outside SUMO's
        default cut [0.2, 2]; (1, 0.1) is SUMO's passenger default, written out."""
        s = f"{self.sigma:g}"
        return {
            "id": self.vtype_id,
            "vClass": "passenger",
            "carFollowModel": "EIDM",
            "sigma": s,
            "sigmaerror": "0",
            "sigmagap": s,
            "sigmaleader": s,
            "minGap": f"{self.min_gap_m:g}",
            "speedFactor": f"normc({speed_factor:g},{speed_dev:g},{SPEED_FACTOR_MIN:g},{SPEED_FACTOR_MAX:g})",
            "laneChangeModel": "LC2013",
            "lcSpeedGain": f"{self.lc_speed_gain:g}",
            "lcAssertive": f"{self.lc_assertive:g}",
            "color": _STYLE_COLORS[self.name],
        }


_STYLE_COLORS = {"aggressive": "0.9,0.5,0.1", "normal": "0.6,0.6,0.6", "cautious": "0.2,0.5,0.9"}

DRIVING_STYLES: dict[str, DrivingStyle] = {
    # sigma and minGap: paper table 4. Lane-change parameters: ours (module docstring).
    "aggressive": DrivingStyle("aggressive", sigma=0.8, min_gap_m=1.6, lc_speed_gain=2.0, lc_assertive=1.5),
    "normal": DrivingStyle("normal", sigma=0.5, min_gap_m=2.0, lc_speed_gain=1.0, lc_assertive=1.0),
    "cautious": DrivingStyle("cautious", sigma=0.25, min_gap_m=2.6, lc_speed_gain=0.5, lc_assertive=0.8),
}
assert tuple(DRIVING_STYLES) == STYLES

AV_VTYPE_ID = "av"


def av_vtype_attributes(speed_limit_mps: float, lane_change_duration_s: float = 0.0,
                        lane_width_m: float = 3.2) -> dict[str, str]:
    """The AV vType. Under agent control its speed and lane are set by the env with
    SUMO's checks off; under ``av_control='sumo'`` SUMO's IDM and LC2013 drive it
    (the "human-like AV" reference). With lane changes that last, its own take
    :data:`AV_LANE_CHANGE_S`, under either control."""
    fast_lane_change = {"maxSpeedLat": f"{lane_width_m / AV_LANE_CHANGE_S:g}"} if lane_change_duration_s > 0 else {}
    return {
        "id": AV_VTYPE_ID,
        "vClass": "passenger",
        "carFollowModel": "IDM",
        "sigma": "0",
        "minGap": "2",
        "accel": "2.6",
        "decel": "4.5",
        "emergencyDecel": "9",
        "speedFactor": "1",
        "speedDev": "0",
        "maxSpeed": f"{speed_limit_mps:g}",
        "laneChangeModel": "LC2013",
        "color": "0.85,0.1,0.1",
        **fast_lane_change,
    }
