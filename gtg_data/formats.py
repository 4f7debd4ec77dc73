"""Every on-disk format gtg-data writes, with its version: the one list.

Each writer and reader takes its format's name and version from here; schemas/README.md ("Formats and
versions") documents each with the same version, and schemas/ specifies it (tests/test_formats.py keeps the
three agreeing). A change of a format's layout or meaning bumps its version here and in schemas/.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, kw_only=True)
class Format:
    """One on-disk format: `name` is the identifier written into the file where the format has one."""

    name: str
    version: int | str  # str "MAJOR.MINOR" for the store, an int elsewhere
    files: str  # what is written in this format
    spec: str  # the document under schemas/ that specifies it

    @property
    def tag(self) -> str:
        """"name/version", the single "format" value of the documents that carry one (e.g. gtg-data-sim/1)."""
        return f"{self.name}/{self.version}"


STORE = Format(name="gtg-data-store", version="2.2", spec="store.md",
               files="the dataset store: zarr.json, gtg_meta.json, manifest/, index/, columns/, units/ ...")
CHECKPOINT = Format(name="gtg-data/gtgnet-checkpoint", version=1, spec="README.md",
                    files="a training run's member checkpoints (torch .pt)")
ENSEMBLE = Format(name="gtg-data/ensemble", version=1, spec="README.md",
                  files="a training run's ensemble.json (members, config, provenance)")
SCORING_WEIGHTS = Format(name="gtg-data/scoring-weights", version=1, spec="README.md",
                         files="a training run's scoring export scoring_weights.npz (BN-folded member weights, "
                               "checkpoint hashes)")
LOADER_STATE = Format(name="gtg-data/loader-state", version=1, spec="README.md",
                      files="the graph stream's resume state inside a training checkpoint")
MISMATCH_TABLE = Format(name="gtg_data.mismatch", version=2, spec="README.md",
                        files="mismatch.parquet of `gtg-data mismatch` (schema metadata key gtg_data.mismatch)")
VIEW = Format(name="gtg.view", version=1, spec="README.md",
              files="the gtg.view metadata record of an inspection MCAP (`gtg-data view`, kind unit|mismatch)")
SESSION = Format(name="x-gtg-schema-version", version=1, spec="README.md",
                 files="the project's MCAP messages (schemas/gtg_*.schema.json)")
OBJECTS = Format(name="gtg-data/objects", version=2, spec="objects.schema.json",
                 files="models/objects.json of a synthetic root's user objects (`gtg-data synth --objects`)")
GRIPPER = Format(name="gtg-data/gripper", version=1, spec="gripper.schema.json",
                 files="gripper model TOML files (gtg_data/grippers/*.toml)")
SIM_SUMMARY = Format(name="gtg-data-sim", version=1, spec="README.md",
                     files="summary.json of `gtg-data simulate`")
EVAL_RESULT = Format(name="gtg-data-eval", version=1, spec="README.md",
                     files="the result JSON of `gtg-data evaluate`")
ABLATION = Format(name="gtg-data/ablation", version=1, spec="README.md",
                  files="ablation.json of `gtg-data ablate`")
DECOMPOSITION_CACHE = Format(name="gtg-sim-decomp", version=1, spec="README.md",
                             files="the CoACD convex-part cache of `gtg-data simulate` (one .npz per mesh)")

FORMATS: tuple[Format, ...] = (STORE, CHECKPOINT, ENSEMBLE, SCORING_WEIGHTS, LOADER_STATE, MISMATCH_TABLE, VIEW, SESSION, OBJECTS,
                               GRIPPER, SIM_SUMMARY, EVAL_RESULT, ABLATION, DECOMPOSITION_CACHE)
