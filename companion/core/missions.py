"""A ground mission's tasks, as the message carries them (JSON text per task), back into config
`Task`s, with the config loader's own checks (unknown keys, types, bounds)."""

from __future__ import annotations

import orjson

from companion.config.params import Task
from companion.config.schema import ConfigError, load


def parse_tasks(texts: tuple[str, ...]) -> tuple[tuple[Task, ...] | None, str | None]:
    """(tasks, None), or (None, why not)."""
    if not texts:
        return None, "no tasks"
    out, problems = [], []
    for i, text in enumerate(texts):
        try:
            raw = orjson.loads(text)
            out.append(load(Task, raw, f"tasks[{i}]"))
        except orjson.JSONDecodeError as e:
            problems.append(f"tasks[{i}]: not JSON ({e})")
        except ConfigError as e:
            problems.extend(e.problems)
    if problems:
        return None, "; ".join(problems)
    return tuple(out), None
