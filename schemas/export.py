"""Write the JSON Schema of every message to ``schemas/json/`` (``make schemas``)."""

from __future__ import annotations

import json
from pathlib import Path

from schemas.messages import ALL_MESSAGES

JSON_DIR = Path(__file__).parent / "json"


def render() -> dict[str, str]:
    """File name -> JSON Schema text, exactly as committed."""
    return {
        f"{name}.json": json.dumps(model.model_json_schema(), indent=2, sort_keys=True) + "\n"
        for name, model in ALL_MESSAGES.items()
    }


def main() -> None:
    JSON_DIR.mkdir(exist_ok=True)
    for stale in JSON_DIR.glob("*.json"):
        stale.unlink()
    for name, text in render().items():
        (JSON_DIR / name).write_text(text)
    print(f"wrote {len(ALL_MESSAGES)} schemas to {JSON_DIR}")


if __name__ == "__main__":
    main()
