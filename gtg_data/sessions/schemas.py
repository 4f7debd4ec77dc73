"""JSON schemas of gtg-data's own MCAP messages (schema encoding "jsonschema", message encoding "json").

These dicts are the source of truth; the same documents are kept in the repository's schemas/ folder
(schemas/gtg_<Name>.schema.json, checked equal by the tests). Binary arrays travel as base64 strings of
little-endian buffers ("contentEncoding": "base64"), so float32 grasp rows round-trip bit-exactly.
"""

from __future__ import annotations

import json
from pathlib import Path

from gtg_data.formats import SESSION

SCHEMA_VERSION = SESSION.version  # bump (gtg_data/formats.py) when a message layout changes

_TIME = {
    "type": "object",
    "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}},
    "required": ["sec", "nsec"],
}
_VEC3 = {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}
_B64 = {"type": "string", "contentEncoding": "base64"}


def _schema(name: str, description: str, properties: dict, required: list[str]) -> dict:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": name,
        "description": description,
        "x-gtg-schema-version": SCHEMA_VERSION,
        "type": "object",
        "properties": {"timestamp": _TIME, **properties},
        "required": ["timestamp", *required],
    }


SCHEMAS: dict[str, dict] = {
    "gtg.GraspCandidates": _schema(
        "gtg.GraspCandidates",
        "4-DoF grasp candidates of one capture in GraspNet's 17-column layout (robot base frame), their "
        "scores, executability, and the chosen row.",
        {
            "frame_id": {"type": "string"},
            "scene": {"type": "integer"},
            "attempt": {"type": "integer"},
            "capture_index": {"type": "integer"},
            "count": {"type": "integer", "minimum": 0},
            "columns": {"type": "array", "items": {"type": "string"}},
            "rows": {**_B64, "description": "count x 17 float32 little-endian, row-major"},
            "scores": {**_B64, "description": "count float32: the scorer's score per row"},
            "executable": {**_B64, "description": "count uint8: 1 where the robot can execute the grasp (IK)"},
            "scorer": {"type": "string"},
            "chosen_index": {"type": "integer", "description": "row executed, -1 when none"},
        },
        ["frame_id", "count", "columns", "rows", "scores", "executable", "scorer", "chosen_index"],
    ),
    "gtg.DeltaJointCommand": _schema(
        "gtg.DeltaJointCommand",
        "A joint-space command sent to the Delta robot and its yaw gripper.",
        {
            "attempt": {"type": "integer"},
            "waypoint": {"type": "string"},
            "theta_deg": _VEC3,
            "yaw_deg": {"type": "number"},
            "target_xyz": _VEC3,
        },
        ["waypoint", "theta_deg", "yaw_deg"],
    ),
    "gtg.DeltaJointState": _schema(
        "gtg.DeltaJointState",
        "Joint angles read back from the Delta robot, with the forward-kinematics effector position.",
        {"attempt": {"type": "integer"}, "theta_deg": _VEC3, "xyz": _VEC3, "yaw_deg": {"type": "number"}},
        ["theta_deg", "xyz", "yaw_deg"],
    ),
    "gtg.GripperState": _schema(
        "gtg.GripperState",
        "State of the two-finger gripper.",
        {"attempt": {"type": "integer"}, "closed": {"type": "boolean"}, "width": {"type": "number"},
         "holding": {"type": "boolean"}},
        ["closed", "width", "holding"],
    ),
    "gtg.GraspOutcome": _schema(
        "gtg.GraspOutcome",
        "Result of one grasp attempt.",
        {
            "scene": {"type": "integer"},
            "attempt": {"type": "integer"},
            "capture_index": {"type": "integer"},
            "chosen_index": {"type": "integer"},
            "grasp": {"type": "array", "items": {"type": "number"}, "minItems": 17, "maxItems": 17},
            "score": {"type": "number"},
            "success": {"type": "boolean"},
            "reason": {"type": "string"},
            "object_id": {"type": "integer"},
            "objects_before": {"type": "integer"},
            "objects_remaining": {"type": "integer"},
            "label": {"type": "object", "description": "the judge's physics (cls, mu_min, collision, empty)"},
        },
        ["scene", "attempt", "success", "reason", "objects_remaining"],
    ),
    "gtg.SimJointState": _schema(
        "gtg.SimJointState",
        "Joint state of the simulated hand during a physics-judged execution (gtg_data.sim).",
        {"attempt": {"type": "integer"}, "phase": {"type": "string"},
         "wrist": {**_VEC3, "description": "wrist position, robot base frame, m"},
         "fingers": {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2,
                     "description": "inward travel of the left and right finger, m"},
         "finger_force": {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2,
                          "description": "finger actuator forces, N"},
         "time": {"type": "number", "description": "simulated time of the execution, s"}},
        ["wrist", "fingers", "time"],
    ),
    "gtg.SceneSummary": _schema(
        "gtg.SceneSummary",
        "End of one scene of a clearing session: objects, successes, attempts, cleared.",
        {"scene": {"type": "integer"}, "objects": {"type": "integer"}, "successes": {"type": "integer"},
         "attempts": {"type": "integer"}, "cleared": {"type": "boolean"}, "stop_reason": {"type": "string"}},
        ["scene", "objects", "successes", "attempts", "cleared"],
    ),
}


def schema_bytes(name: str) -> bytes:
    """Canonical JSON bytes of a schema (what goes into the MCAP Schema record)."""
    return json.dumps(SCHEMAS[name], indent=2, sort_keys=True).encode()


def schema_file_name(name: str) -> str:
    return name.replace(".", "_") + ".schema.json"


def write_schema_files(folder: str | Path) -> list[Path]:
    """Write every schema as <folder>/gtg_<Name>.schema.json (to refresh the repository's schemas/)."""
    folder = Path(folder)
    out = []
    for name in SCHEMAS:
        p = folder / schema_file_name(name)
        p.write_bytes(schema_bytes(name) + b"\n")
        out.append(p)
    return out
