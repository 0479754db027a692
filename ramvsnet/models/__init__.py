"""The networks: FPN/RFP features, cost aggregation, 3D U-Net, heads, θ-fusion, the cascade, weight files, and
``execution.py``, how a forward runs (the reference path and the fast inference path).

Import the cascade and the weight helpers from their modules (``ramvsnet.models.cascade``,
``ramvsnet.models.weights``); this package exposes the light, dependency-free pieces.
"""

from ramvsnet.models.config import ModelConfig
from ramvsnet.models.fusion import expected_depth, fusion_weights, theta_fusion
from ramvsnet.models.outputs import MVSOutput, StageOutput

__all__ = ["MVSOutput", "ModelConfig", "StageOutput", "expected_depth", "fusion_weights", "theta_fusion"]
