"""Reading what the CLI prints as the ``--json`` contract states it: strict JSON (RFC 8259).

``json.loads`` accepts ``NaN``, ``Infinity`` and ``-Infinity``, which strict parsers (and other
languages) refuse; these helpers refuse them too, so a test that reads a command's output fails
if a non-finite number ever reaches it.
"""

import json


def _refuse(constant):
    raise ValueError(f"not strict JSON: {constant}")


def loads(text: str):
    """``json.loads`` that refuses NaN and ±Infinity."""
    return json.loads(text, parse_constant=_refuse)


def last_json(stdout: str):
    """The last line of a command's stdout, parsed strictly."""
    return loads(stdout.strip().splitlines()[-1])
