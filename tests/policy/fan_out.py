"""Answers that fan one answer out into many model calls, for the tests of the per-episode
limits (in process: test_model_limits.py; through `capbench run`: test_hostile_runs.py).

- `FGEN_FAN_OUT`: a program calling 20 undefined functions, and an fgen answer for each
  that calls 20 more: 1 + 20 + 400 = 421 calls with no limit.
- `PARSE_LOOP`: 150 `parse_obj_name` calls, each caught: 151 calls with no limit.
- `tool_loop`: a multi_agent ObjectParser that records objects again and again and never
  hands off: as many calls as the agent loop's turns.
"""

from __future__ import annotations

import json
import re

FAN = 20
FGEN_FAN_OUT_CALLS = 1 + FAN + FAN * FAN
FGEN_FAN_OUT = "".join(f"f{i}()\n" for i in range(FAN))
LOOP = 150
PARSE_LOOP = (f"for i in range({LOOP}):\n    try:\n"
              "        parse_obj_name('the red block', f'objects = {get_obj_names()}')\n"
              "    except Exception:\n        pass\n")
PARSE_LOOP_CALLS = 1 + LOOP
_DEFINE = re.compile(r"define function: (\w+)\(")


def fgen_answer(query: str) -> str:
    """fgen's answer to `query` (its last user message): `f<i>` calls 20 undefined `g`s."""
    found = _DEFINE.findall(query)
    name = found[-1] if found else "f"
    if name.startswith("f"):
        body = "".join(f"    g{name[1:]}_{j}()\n" for j in range(FAN))
        return f"def {name}():\n{body}"
    return f"def {name}():\n    return 1\n"


TOOL_LOOP_NAME = "parse_objects"
TOOL_LOOP_ARGUMENTS = json.dumps({"objects": {}})
