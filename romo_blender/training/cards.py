"""Model cards: the JSON written beside each exported ONNX model."""

import datetime
import json
import os


def write_card(card: dict, card_path: str, onnx_path: str) -> dict:
    """Stamp ``card`` with the date and the ONNX file's size (its last keys) and write it."""
    card["date"] = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    card["onnx_bytes"] = os.path.getsize(onnx_path)
    with open(card_path, "w") as f:
        json.dump(card, f, indent=1)
    return card


def read_card(path) -> dict:
    """A model card's contents, {} where there is none or it is not JSON (a start without a card
    then takes the defaults)."""
    try:
        with open(path) as fh:
            card = json.load(fh)
    except (OSError, ValueError):
        return {}
    return card if isinstance(card, dict) else {}


def eta(started: float, budget_s: float, now: float) -> str:
    """' ETA 21:07 (12.0 min left)': when a time-budgeted run ends, for its progress lines."""
    left = max(0.0, started + budget_s - now)
    return f" ETA {datetime.datetime.fromtimestamp(now + left).strftime('%H:%M')} ({left / 60:.1f} min left)"
