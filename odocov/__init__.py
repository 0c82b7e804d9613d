"""odocov: how far to trust wheel odometry.

Recursive covariance propagation of differential-drive dead reckoning (De Cecco,
Baglivo & Angrilli, IEEE TIM 56(3), 2007), with the exact first-order method and
sigma points beside it, replayed on recorded logs and checked against a reference system.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the names below are imported when first used (see __getattr__)
    from odocov.errors import LogFormatError, OdocovError, ParamsError, TopicNotFoundError
    from odocov.log import EncoderSamples, Fixes, Log, OdometryTrack, WheelUnit
    from odocov.params import ModelForm, ModelUncertainty, RobotParams, load_params
    from odocov.propagation import Integration, Method, Propagation, make_propagator, propagate

__version__ = "0.1.0"

#: Where each public name lives. ``import odocov`` loads none of them, so that the
#: command line starts without numpy (``odocov --help`` needs only click).
_PUBLIC = {
    "odocov.errors": ("LogFormatError", "OdocovError", "ParamsError", "TopicNotFoundError"),
    "odocov.log": ("EncoderSamples", "Fixes", "Log", "OdometryTrack", "WheelUnit"),
    "odocov.params": ("ModelForm", "ModelUncertainty", "RobotParams", "load_params"),
    "odocov.propagation": (
        "Integration",
        "Method",
        "Propagation",
        "make_propagator",
        "propagate",
    ),
}
_MODULE_OF = {name: module for module, names in _PUBLIC.items() for name in names}


def __getattr__(name: str) -> Any:
    """Import a public name on first use (PEP 562)."""
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module 'odocov' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


__all__ = [
    "EncoderSamples",
    "Fixes",
    "Integration",
    "Log",
    "LogFormatError",
    "Method",
    "ModelForm",
    "ModelUncertainty",
    "OdocovError",
    "OdometryTrack",
    "ParamsError",
    "Propagation",
    "RobotParams",
    "TopicNotFoundError",
    "WheelUnit",
    "__version__",
    "load_params",
    "make_propagator",
    "propagate",
]


def __dir__() -> list[str]:
    return sorted(__all__)
