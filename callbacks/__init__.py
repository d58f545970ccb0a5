"""Lightning callbacks of ogm_lightning: see the predictions, not only the numbers.

Each is configured in YAML by ``class_path`` (see ``configs/trainer/callbacks.yaml``):

* :class:`PredictionGrid`: inputs, ground truth and prediction every third future frame.
* :class:`SemanticMaps`: the same layout for the semantic channels as one RGB map.
* :class:`RolloutVideo`: GIF of ground truth beside prediction over the long-test rollout.
* :class:`HorizonCurves`: every metric against the prediction step, plot + CSV.
* :class:`ReliabilityDiagram`: the calibration of the occupancy probability at test end.
* :class:`ClassStatistics`: the data set's class table, once.
* :class:`PredictionWriter`: ``predict`` streams its predictions into ``<run_dir>/predictions/``.
* :class:`OGMSaveConfigCallback` / :func:`push_config`: the resolved CLI config into ``wandb.config``.

Files go to ``<run_dir>/media/…`` and ``<run_dir>/tables/…`` whatever the logger; W&B and
TensorBoard loggers also receive them. Rendering lives in :mod:`ogm_lightning.viz`.
"""

from ogm_lightning.callbacks.class_statistics import ClassStatistics
from ogm_lightning.callbacks.horizon_curves import HorizonCurves
from ogm_lightning.callbacks.prediction_grid import PredictionGrid
from ogm_lightning.callbacks.prediction_writer import PredictionWriter
from ogm_lightning.callbacks.reliability_diagram import ReliabilityDiagram
from ogm_lightning.callbacks.rollout_video import RolloutVideo
from ogm_lightning.callbacks.semantic_maps import SemanticMaps
from ogm_lightning.callbacks.wandb_config import OGMSaveConfigCallback, push_config, resolved_config

__all__ = [
    "ClassStatistics",
    "HorizonCurves",
    "OGMSaveConfigCallback",
    "PredictionGrid",
    "PredictionWriter",
    "ReliabilityDiagram",
    "RolloutVideo",
    "SemanticMaps",
    "push_config",
    "resolved_config",
]
