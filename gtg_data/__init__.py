"""gtg-data: GraspNet-1Billion scenes to relabelled, sharded training graphs for Grasp the Graph 2.0.

The supported public API is PUBLIC_API below: the modules a user may import and the names in each (the
`gtg-data` CLI is the other supported interface). Every other module and name is private and may change
without notice. The listed functions and methods keep at most three data arguments positional (options are
keyword-only; LIBRARY_CONSTRUCTED names the listed types only the library constructs) and the listed
*Config / *Result dataclasses are frozen and keyword-only (tests/test_public_api.py checks all three; docs/ARCHITECTURE.md, "Public API", lists the same). Nothing
is imported here, so `import gtg_data` stays cheap; import the listed modules themselves.
"""

__version__ = "0.1.0"

PUBLIC_API: dict[str, tuple[str, ...]] = {
    # shared types and helpers
    "gtg_data.errors": ("GtgDataError", "FileError", "GraspNetFormatError", "CheckpointError", "SessionLogError",
                        "SchemaError", "StoreError", "DumpFormatError", "ReachabilityError", "ObjectsError",
                        "CameraError", "NotMcapError", "WhereError"),
    "gtg_data.grasp": ("GraspArray",),
    "gtg_data.label_classes": ("CLASS_COLLISION", "CLASS_LOW_QUALITY", "CLASS_FEASIBLE", "SCORE_COLLISION",
                               "SCORE_LOW_QUALITY", "class_of_score"),
    "gtg_data.cameras": ("CAMERAS", "resolve_camera", "resolve_cameras"),
    "gtg_data.ids": ("parse_ids", "format_ids"),
    "gtg_data.config": ("to_dict", "from_dict", "config_hash", "load_toml", "override"),
    "gtg_data.files": ("atomic_path", "write_json"),
    "gtg_data.progress": ("progress",),
    # data: GraspNet layout, synthetic scenes
    "gtg_data.graspnet": ("GraspNetRoot", "Frame", "load_frame_dir", "SPLITS", "CAMERAS", "IMAGE_SIZE"),
    "gtg_data.graspnet.sdf": ("SdfGrid", "read_sdf", "write_sdf", "sdf_from_mesh"),
    "gtg_data.synth": ("SynthConfig", "synthesize"),
    "gtg_data.synth.objects": ("ObjectsConfig", "ingest_objects", "inspect_objects", "load_objects"),
    # candidates, labels, graphs, evaluation
    "gtg_data.candidates": ("CloudConfig", "prepare_cloud", "cloud_from_depth", "GPGConfig", "generate_gpg",
                            "CandidateSet", "inpaint_depth", "grasp_nms", "DualCloudConfig",
                            "dual_cloud_candidates", "TopDownConfig", "generate_topdown"),
    "gtg_data.candidates.plot": ("plot_grasps", "draw_grasps"),
    "gtg_data.labels": ("Gripper", "load_gripper", "SceneModel", "LabelConfig", "relabel", "LabelResult"),
    "gtg_data.labels.dense": ("DenseLabelConfig", "write_dense_labels"),
    "gtg_data.graphs": ("GraphConfig", "build_graphs", "CSRGraphs", "densify"),
    "gtg_data.evaluation": ("EvalConfig", "evaluate_frame", "evaluate_dump", "format_results"),
    # the store and the pipeline that builds it
    "gtg_data.store": ("open_store", "Store", "StoreWriter", "StoreMeta"),
    "gtg_data.store.tools.summary": ("current_stats", "format_summary"),
    "gtg_data.pipeline": ("PipelineConfig", "load_recipe", "with_overrides", "run_pipeline"),
    "gtg_data.unit_plan": ("plan_units", "enumerate_units", "UnitPlan"),
    "gtg_data.fanout": ("run_units", "Outcome"),
    # learning: loader, model, training, inference, ablation, demo
    "gtg_data.loader": ("LoaderConfig", "RebalancedSampler", "GraphStream", "InMemoryStore", "to_pyg_batch"),
    "gtg_data.model": ("GtGNetConfig", "GtGNet", "Ensemble", "FusedEnsemble", "save_checkpoint", "load_model",
                       "load_ensemble"),
    "gtg_data.train": ("TrainConfig", "train_ensemble", "load_trained_ensemble"),
    "gtg_data.predict": ("PredictConfig", "Predictor", "score_graphs", "score_candidates", "graph_scorer",
                         "predict_frames"),
    "gtg_data.ablate": ("AblationConfig", "run_ablation", "format_table"),
    "gtg_data.demo": ("DemoTrainConfig", "train_predict_evaluate"),
    # analyses, physics, the robot cell, inspection
    "gtg_data.analysis": ("MismatchConfig", "run_mismatch"),
    "gtg_data.sim": ("SimConfig", "HandConfig", "WorldConfig", "TrialConfig", "DecompConfig", "decompose",
                     "world_from_frame", "run_trial", "TrialResult"),
    "gtg_data.sim.run": ("run_simulate",),
    "gtg_data.cell": ("CellConfig", "run_cell", "replay_session"),
    "gtg_data.sessions": ("read_session",),
    "gtg_data.views.unit": ("view_unit",),
    "gtg_data.views.mismatch": ("write_mismatch_mcap",),
    "gtg_data.views.gallery": ("gallery_from_store", "gallery_from_mismatch"),
}

# Listed types that a user receives from the library and uses (attributes, methods) but does not construct:
# GraspNetRoot.scene(..).camera(..).frame(..) / load_frame_dir make a Frame, open_store a Store and its
# StoreMeta, load_gripper a Gripper. Their constructors are private; their public methods follow the rules.
LIBRARY_CONSTRUCTED: tuple[str, ...] = ("gtg_data.graspnet.Frame", "gtg_data.store.Store", "gtg_data.store.StoreMeta",
                                        "gtg_data.labels.Gripper")
