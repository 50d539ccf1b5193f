"""The adaptation state on disk, beside the cycle log, so it survives a restart.

``<log>.adaptation.json`` (for ``--log run.jsonl``: ``run.adaptation.json``) holds, per
requirement, the companion.adaptation.TrackerState and the identity of the model it was learnt
with (kind, target, horizon, weights and calibration digests): offsets learnt for one model are
meaningless for another, so a state whose model differs is refused, never silently reused or
dropped (start afresh with ``--reset-adaptation``). Written atomically (temp file + rename) at
the end of every taxi run and at exit.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping
from pathlib import Path

from companion.adaptation import TrackerState
from companion.decisions import Requirement
from companion.errors import CompanionError

FORMAT = "companion-adaptation"
VERSION = 1


def state_path(log_path: str | Path) -> Path:
    """Where the state of a run logging to ``log_path`` lives."""
    return Path(log_path).with_suffix(".adaptation.json")


def model_identity(forecaster) -> str:
    """A string that changes whenever the model's forecasts could: kind, target, horizon,
    step, weights digest and calibration (for models without artifact metadata: their kind)."""
    spec = forecaster.spec
    meta = getattr(forecaster, "meta", None) or {}
    cal = meta.get("calibration")
    cal_digest = (
        hashlib.sha256(json.dumps(cal, sort_keys=True).encode()).hexdigest()[:16] if cal else "-"
    )
    weights = str(meta.get("weights_sha256", "-"))[:16]
    return f"{spec.kind}/{spec.target}/h{spec.horizon}/dt{spec.dt_s:g}/w{weights}/c{cal_digest}"


def save_states(
    path: str | Path,
    states: tuple[tuple[Requirement, TrackerState], ...],
    identities: Mapping[Requirement, str],
) -> None:
    """Write ``states`` (MonitorCore.adaptation_states()) with each model's identity."""
    body = {
        "format": FORMAT,
        "version": VERSION,
        "requirements": {
            req.value: {"model": identities[req], "state": st.to_json()} for req, st in states
        },
    }
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(json.dumps(body, indent=1) + "\n")
    os.replace(tmp, p)


def load_states(
    path: str | Path, identities: Mapping[Requirement, str]
) -> dict[Requirement, TrackerState]:
    """The persisted states for the requirements in ``identities`` ({} when there is no file).
    CompanionError (one line) for an unreadable file or a state learnt with another model."""
    p = Path(path)
    if not p.exists():
        return {}
    hint = "start afresh with --reset-adaptation"
    try:
        body = json.loads(p.read_text())
        if body.get("format") != FORMAT or body.get("version") != VERSION:
            raise ValueError(f"expected format {FORMAT!r} version {VERSION}")
        out = {}
        for name, entry in body["requirements"].items():
            req = Requirement(name)
            if req not in identities:
                continue
            if entry["model"] != identities[req]:
                raise CompanionError(
                    f"adaptation state {p}: {name} was learnt with model {entry['model']}, "
                    f"the monitor now runs {identities[req]}; {hint}"
                )
            s = entry["state"]
            out[req] = TrackerState(
                float(s["q"]),
                float(s["step"]),
                float(s["bound"]),
                tuple(float(o) for o in s["offsets"]),
                int(s["updates"]),
                int(s["misses"]),
            )
        return out
    except CompanionError:
        raise
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise CompanionError(f"adaptation state {p}: unreadable ({exc}); {hint}") from None
