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
