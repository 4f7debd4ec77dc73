"""SessionWriter: one MCAP file per cell session, written in small chunks so a crash loses little."""

from __future__ import annotations

import base64
import json
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import register_schema as register_protobuf_schema

import gtg_data
from gtg_data.grasp import COLUMN_NAMES, GraspArray
from gtg_data.sessions import foxglove as fx
from gtg_data.sessions import topics
from gtg_data.sessions.schemas import schema_bytes

PROFILE = ""  # no ROS profile: Foxglove protobuf + JSON messages
LIBRARY = f"gtg-data {gtg_data.__version__}"
DEFAULT_CHUNK_SIZE = 256 * 1024  # bytes; small so a cut-off recording keeps all but its last chunk


def b64(array: np.ndarray, dtype: str) -> str:
    return base64.b64encode(np.ascontiguousarray(array, dtype).tobytes()).decode("ascii")


def time_json(ns: int) -> dict:
    return {"sec": int(ns) // 1_000_000_000, "nsec": int(ns) % 1_000_000_000}


class SessionWriter:
    """Write a cell session to `path`. Use as a context manager; `finish()` writes the summary/index."""

    def __init__(self, path: str | Path, *, chunk_size: int = DEFAULT_CHUNK_SIZE, compression: str = "zstd",
                 depth_encoding: str = "32FC1"):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "wb")
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
        if compression not in comp:
            raise ValueError(f"compression must be one of {sorted(comp)}, got {compression!r}")
        self._w = Writer(self._fh, chunk_size=chunk_size, compression=comp[compression])
        self._w.start(profile=PROFILE, library=LIBRARY)
        self.depth_encoding = depth_encoding
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        self.counts: dict[str, int] = {}
        self._finished = False

    # -- registration ------------------------------------------------------------------------------
    def _proto_channel(self, topic: str, cls) -> int:
        if topic not in self._channels:
            name = cls.DESCRIPTOR.full_name
            if name not in self._schemas:
                self._schemas[name] = register_protobuf_schema(self._w, cls)
            self._channels[topic] = self._w.register_channel(topic, "protobuf", self._schemas[name])
        return self._channels[topic]

    def _json_channel(self, topic: str, schema: str) -> int:
        if topic not in self._channels:
            if schema not in self._schemas:
                self._schemas[schema] = self._w.register_schema(schema, "jsonschema", schema_bytes(schema))
            self._channels[topic] = self._w.register_channel(topic, "json", self._schemas[schema])
        return self._channels[topic]

    def _add(self, channel: int, topic: str, ns: int, data: bytes) -> None:
        seq = self._seq.get(channel, 0) + 1
        self._seq[channel] = seq
        self._w.add_message(channel, log_time=int(ns), data=data, publish_time=int(ns), sequence=seq)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def proto(self, topic: str, msg, ns: int) -> None:
        self._add(self._proto_channel(topic, type(msg)), topic, ns, msg.SerializeToString())

    def json(self, topic: str, schema: str, payload: dict, ns: int) -> None:
        body = {"timestamp": time_json(ns), **payload}
        self._add(self._json_channel(topic, schema), topic, ns, json.dumps(body).encode())

    # -- session content -----------------------------------------------------------------------------
    def metadata(self, name: str, data: dict) -> None:
        """An MCAP metadata record; values that are not strings are stored as JSON."""
        self._w.add_metadata(name, {k: v if isinstance(v, str) else json.dumps(v) for k, v in data.items()})

    def log_capture(self, capture, *, base_frame: str = topics.BASE_FRAME) -> None:
        """Depth, RGB, (label), camera info and the camera->base transform of one Capture."""
        ns = capture.timestamp_ns
        self.proto(topics.DEPTH, fx.depth_image(capture.depth, ns, capture.frame_id, encoding=self.depth_encoding), ns)
        if capture.rgb is not None:
            self.proto(topics.COLOR, fx.rgb_image(capture.rgb, ns, capture.frame_id), ns)
        if capture.label is not None:
            self.proto(topics.LABEL, fx.label_image(capture.label, ns, capture.frame_id), ns)
        self.proto(topics.CAMERA_INFO, fx.camera_calibration(capture.intrinsics, capture.width, capture.height, ns=ns,
                                                             frame_id=capture.frame_id), ns)
        if capture.camera_to_base is not None:
            self.proto(topics.TF, fx.frame_transform(capture.camera_to_base, ns, parent=base_frame, child=capture.frame_id), ns)

    def log_cloud(self, points: np.ndarray, ns: int, *, frame_id: str = topics.BASE_FRAME) -> None:
        self.proto(topics.POINTS, fx.point_cloud(points, ns, frame_id), ns)

    def log_candidates(self, grasps: GraspArray, scores: np.ndarray, executable: np.ndarray, *, ns: int,
                       scene: int, attempt: int, capture_index: int, scorer: str, chosen_index: int,
                       frame_id: str = topics.BASE_FRAME, markers: int = 20) -> None:
        """All candidates (gtg.GraspCandidates) plus SceneUpdates of the best `markers` and of the chosen one."""
        scores = np.asarray(scores, np.float32)
        self.json(topics.CANDIDATES, "gtg.GraspCandidates", {
            "frame_id": frame_id, "scene": int(scene), "attempt": int(attempt), "capture_index": int(capture_index),
            "count": len(grasps), "columns": COLUMN_NAMES, "rows": b64(grasps.array, "<f4"),
            "scores": b64(scores, "<f4"), "executable": b64(np.asarray(executable, bool), "u1"),
            "scorer": scorer, "chosen_index": int(chosen_index),
        }, ns)
        if markers and len(grasps) and np.isfinite(scores).any():
            rank = np.where(np.asarray(executable, bool) & np.isfinite(scores), scores, -np.inf)
            order = np.argsort(-rank, kind="stable")[:min(markers, int(np.isfinite(rank).sum()))]
            shown = GraspArray(grasps.array[order].copy())
            shown.array[:, 0] = scores[order]
            self.proto(topics.CANDIDATE_MARKERS, fx.grasp_scene_update(shown, ns, frame_id, entity_prefix="candidate_",
                                                                       color=(0.9, 0.7, 0.1, 0.4)), ns)
        if chosen_index >= 0:
            chosen = GraspArray(grasps.array[[chosen_index]].copy())
            chosen.array[:, 0] = scores[chosen_index]
            self.proto(topics.CHOSEN, fx.grasp_scene_update(chosen, ns, frame_id, entity_prefix="chosen_"), ns)

    def log_joint_command(self, ns: int, *, attempt: int, waypoint: str, theta: np.ndarray, yaw: float, xyz) -> None:
        self.json(topics.JOINT_COMMAND, "gtg.DeltaJointCommand", {
            "attempt": int(attempt), "waypoint": waypoint, "theta_deg": np.rad2deg(theta).tolist(),
            "yaw_deg": float(np.rad2deg(yaw)), "target_xyz": np.asarray(xyz, float).tolist()}, ns)

    def log_joint_state(self, state, attempt: int) -> None:
        self.json(topics.JOINT_STATE, "gtg.DeltaJointState", {
            "attempt": int(attempt), "theta_deg": np.rad2deg(state.theta).tolist(),
            "xyz": np.asarray(state.xyz, float).tolist(), "yaw_deg": float(np.rad2deg(state.yaw))}, state.timestamp_ns)

    def log_gripper(self, state, attempt: int) -> None:
        self.json(topics.GRIPPER, "gtg.GripperState", {
            "attempt": int(attempt), "closed": bool(state.gripper_closed), "width": float(state.gripper_width),
            "holding": bool(state.holding)}, state.timestamp_ns)

    def log_sim_state(self, ns: int, *, attempt: int, poses: dict, joints: dict, hand: np.ndarray,
                      base_frame: str = topics.BASE_FRAME) -> None:
        """One sample of a simulated execution: a FrameTransform per object (child `object_<id>`) and for the
        hand (child `sim_hand`), and the simulated joint state."""
        for oid, T in poses.items():
            self.proto(topics.SIM_OBJECTS, fx.frame_transform(T, ns, parent=base_frame, child=f"object_{int(oid)}"), ns)
        self.proto(topics.SIM_HAND, fx.frame_transform(hand, ns, parent=base_frame, child="sim_hand"), ns)
        self.json(topics.SIM_JOINT_STATE, "gtg.SimJointState", {"attempt": int(attempt), **joints}, ns)

    def log_outcome(self, ns: int, payload: dict) -> None:
        self.json(topics.OUTCOME, "gtg.GraspOutcome", payload, ns)

    def log_scene_summary(self, ns: int, payload: dict) -> None:
        self.json(topics.SCENE_SUMMARY, "gtg.SceneSummary", payload, ns)

    def flush(self) -> None:
        """Close the open chunk and push it to disk, so everything logged so far survives a crash."""
        flush = getattr(self._w, "flush", None)  # mcap >= 1.2; older versions only flush at chunk_size
        if flush is not None:
            flush()
        self._fh.flush()

    def finish(self) -> None:
        if not self._finished:
            self._finished = True
            self._w.finish()
            self._fh.close()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        # On an exception the summary is still written: everything logged stays readable.
        self.finish()
