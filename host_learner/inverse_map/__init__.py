"""The inverse map kinematics → activations, trained by Levenberg–Marquardt
(docs/learner.md, docs/inverse_map.md).

A multilayer perceptron 6 → hidden → k, tanh hidden units and linear outputs, float64
throughout, inputs and targets scaled to [−1, 1] by the range of the first fit's data.
The modules, in reading order: `network` (the layers, the Nguyen–Widrow start),
`split` (data checks, the seeded 70/15/15 split), `gauss_newton` (the output layer
solved by least squares for each hidden layer, and the closed-form Gauss–Newton matrix
of what remains, with its derivation), `trainlm` (the Levenberg–Marquardt loop),
`record` (what a training did), `model` (`InverseMap`: fit, refine, predict), `files`
(its file).
The settings are `host_learner.map_config.MapConfig` (importable without torch).
"""

from host_learner.inverse_map.model import InverseMap
from host_learner.inverse_map.record import TrainingRecord
from host_learner.inverse_map.split import min_samples, split_indices
from host_learner.inverse_map.trainlm import EpochCallback
from host_learner.map_config import MapConfig

__all__ = ["EpochCallback", "InverseMap", "MapConfig", "TrainingRecord", "min_samples", "split_indices"]
