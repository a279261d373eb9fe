"""The reproduction: its recipes (:mod:`~trajwp.pipeline.presets`), its stages
(:mod:`~trajwp.pipeline.reproduce`) and writing the shipped checkpoints (:mod:`~trajwp.pipeline.ship`).

The names live here, without the heavy imports, for the command line's parser
(``tests/test_reproduce.py`` checks them against the presets and the stages)."""

PRESET_NAMES = ("tiny", "small", "paper")
STAGE_NAMES = (
    "dataset",
    "collect",
    "twp",
    "cwp_depth",
    "cwp_rgbd",
    "encoder",
    "ten",
    "ten_no_trajectory",
    "ten_cwp",
    "predictor_benchmark",
    "nav_benchmark",
    "report",
)
