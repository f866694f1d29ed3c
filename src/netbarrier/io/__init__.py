"""Edge layer: model files and expressions in, errors out as ModelFileError."""

from .expressions import ExpressionError, parse_polynomial
from .model_file import Model, ModelFileError, load_model, loads_model

__all__ = ["parse_polynomial", "ExpressionError", "load_model", "loads_model", "Model", "ModelFileError"]
