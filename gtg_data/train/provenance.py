"""What an ensemble was trained on (from its ensemble.json), for `gtg-data predict` to report, and a hint when
the frames it is asked to score differ from its training data."""

from __future__ import annotations

from gtg_data.ids import format_ids

PAPER_EPOCHS = 500  # paper, sub:m5 (TrainConfig's default)
BRIEF_EPOCHS = 50  # fewer epochs than this (a tenth of the paper's): the scores are rough


def training_summary(ensemble_json: dict) -> dict:
    """{members, epochs, store, store_graphs, scenes, data (real|synthetic|unknown), root, recipe, text}."""
    members = ensemble_json.get("members", [])
    done = [m.get("epochs_done") for m in members if m.get("epochs_done") is not None]
    epochs = min(done) if done else ensemble_json.get("config", {}).get("epochs")
    src = ensemble_json.get("store_source") or {}
    data = src.get("kind") if src.get("kind") in ("real", "synthetic") else "unknown"
    recipe = "the store's recorded recipe" if ensemble_json.get("pipeline_config") else "the default recipe"
    scenes = format_ids(ensemble_json.get("scenes", []))
    what = {"synthetic": "synthesized scenes", "real": "real GraspNet scenes", "unknown": "scenes"}[data]
    text = (f"{len(members)} member(s) trained {epochs} epoch(s) on {ensemble_json.get('store_num_graphs', 0):,} graphs of "
            f"{what} {scenes} (store {ensemble_json.get('store')}"
            + (f", root {src['root']}" if src.get("root") else "") + f"), candidates and graphs by {recipe}")
    return {"members": len(members), "epochs": epochs, "store": ensemble_json.get("store"),
            "store_graphs": ensemble_json.get("store_num_graphs"), "scenes": scenes, "data": data,
            "root": src.get("root") or None, "recipe": recipe, "text": text}


def data_hint(summary: dict, input_kind: str) -> str | None:
    """A hint when the model's training differs from what it scores now (`input_kind`: real | synthetic), or
    when it was trained briefly; None when nothing stands out."""
    notes = []
    if summary["data"] == "synthetic" and input_kind == "real":
        notes.append("the model was trained on synthesized scenes only and scores a real frame: expect its scores "
                     "off the labels' scale (often all negative); the ranking may still help, or train on real data")
    elif summary["data"] == "real" and input_kind == "synthetic":
        notes.append("the model was trained on real scenes and scores a synthesized frame: its scores may not "
                     "transfer")
    if summary["epochs"] is not None and summary["epochs"] < BRIEF_EPOCHS:
        notes.append(f"it was trained {summary['epochs']} epoch(s) (the paper trains {PAPER_EPOCHS}): scores are rough")
    return "; ".join(notes) or None


__all__ = ["training_summary", "data_hint"]
