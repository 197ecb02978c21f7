"""Judging calibrations against a simulated truth: a frame's verdict and the coverage.

A run ends in one of four verdicts: ``frame`` (written, no warning),
``warned`` (written with a warning), ``refused`` (the validity gate wrote
nothing) or ``stopped`` (a safe stop: nothing written). A wrong frame that is
warned about, refused or stopped is not passed as right; a ``frame`` is
*covered* when its error lies within ``MAHALANOBIS_99`` of its own reported
covariance, in translation and in rotation each (3.37 is the 99 % point of a
3-D chi: a frame outside it by chance is 1 in 100). The rows are
``tactcal bench accuracy``'s: ``verdict``, ``translation_mm``, ``rotation_deg``,
``mahalanobis_translation``, ``mahalanobis_rotation``, ``slip_m``.

A refusal, stop or warning is judged by whether it *names a cause* the harsh world drew
(:func:`drawn_causes`: a mirrored map, a slip, a lagging sensor, a pitch off, faulty taxels):
the operator acts on what the message says, and a mirrored map refused as a moving object, or
a lagging sensor as a slipping grasp, sends them to re-grip a tool that was fine.
"""

from __future__ import annotations

MAHALANOBIS_99 = 3.368  # sqrt(chi2.ppf(0.99, 3))
SLIP_MUST_FLAG_M = 2e-4  # a slip of this much or more must be warned about or refused
PITCH_CAUSE = 0.01  # a taxel pitch this far off moves contacts at the pad's edge by 0.4 mm
DELAY_CAUSE_S = 0.015  # a sensor this late makes the force servo ring (over-force stops): the
# drawn delay and the least transfer latency, which no clock shows either (bench accuracy's
# true delay)
DELAY_WITHIN_S = 0.002  # the fitted delay within this of the true one, where a frame is written
# the drawn effects a message must name, most telling first, and words that name each
CAUSE_WORDS = {
    "mirror": ("taxel map looks mirrored",),
    "slip": ("moved in its grasp",),
    "delay": ("delay", "lag"),
    "pitch": ("pitch",),
    "taxels": ("looks dead", "looks hot", "dead or hot taxel"),
}


def drawn_causes(world: dict) -> list[str]:
    """The effects a harsh world drew that a refusal may have to name, most telling first."""
    h = (world or {}).get("harsh") or {}
    slip = h.get("slip") or {}
    taxels = h.get("taxels") or {}
    drawn = {"mirror": bool(h.get("mirror")),
             "slip": (slip.get("applied_m") or 0.0) >= SLIP_MUST_FLAG_M,
             "delay": h.get("sensor_delay_s", 0.0) + h.get("latency_base_s", 0.0)
             >= DELAY_CAUSE_S,
             "pitch": abs(h.get("pitch_rel_error", 0.0)) >= PITCH_CAUSE,
             "taxels": bool(taxels.get("dead") or taxels.get("hot"))}
    return [c for c in CAUSE_WORDS if drawn[c]]


def drawn_cause(world: dict) -> str:
    """The most telling effect a harsh world drew ('' for none)."""
    causes = drawn_causes(world)
    return causes[0] if causes else ""


def names_cause(row: dict) -> bool | None:
    """Whether a refusal, a stop or a warned frame outside its sigma names a cause the world
    drew (None: nothing to name, or a frame within its sigma: it may be written as it is).
    The run's warnings count with its refusal."""
    causes = drawn_causes(row.get("world") or {})
    verdict = row.get("verdict")
    if not causes or verdict not in ("refused", "stopped", "warned"):
        return None
    if verdict == "warned" and _within(row):
        return None
    text = " ".join([row.get("why") or "", *row.get("warnings", [])])
    return any(w in text for c in causes for w in CAUSE_WORDS[c])


def _within(row: dict) -> bool:
    return (row["mahalanobis_translation"] <= MAHALANOBIS_99
            and row["mahalanobis_rotation"] <= MAHALANOBIS_99)


def covered(row: dict) -> bool:
    """Not passed as right when wrong: refused, stopped, warned, or within its own sigma."""
    if row["verdict"] in ("refused", "stopped", "warned"):
        return True
    return row["verdict"] == "frame" and _within(row)


def summarize(rows: list[dict], max_translation_mm: float = 0.5,
              max_rotation_deg: float = 0.3) -> dict:
    """Coverage, false alarms and the slips' outcome over trials (``row['verdict']`` etc.)."""
    n = len(rows)
    flagged = [r for r in rows if r["verdict"] in ("refused", "stopped", "warned")]
    frames = [r for r in rows if r["verdict"] == "frame"]
    slips = [r for r in rows if r.get("slip_m", 0.0) >= SLIP_MUST_FLAG_M]
    return {
        "trials": n,
        "coverage": sum(covered(r) for r in rows) / n if n else float("nan"),
        "verdicts": {v: sum(r["verdict"] == v for r in rows)
                     for v in ("frame", "warned", "refused", "stopped")},
        "flagged": len(flagged),  # on a world the estimators model: false alarms
        "slips_to_flag": len(slips),
        "slips_flagged": sum(r["verdict"] != "frame" for r in slips),
        "frames_within_goal": sum(r["translation_mm"] < max_translation_mm
                                  and r["rotation_deg"] < max_rotation_deg for r in frames),
        "frames": len(frames),
        "causes_to_name": sum(names_cause(r) is not None for r in rows),
        "causes_named": sum(names_cause(r) is True for r in rows),
        "within_sigma": sum(r["verdict"] != "stopped"
                            and r["mahalanobis_translation"] <= MAHALANOBIS_99
                            and r["mahalanobis_rotation"] <= MAHALANOBIS_99 for r in rows),
    }
