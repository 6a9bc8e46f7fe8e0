"""Fill methods, registered by name (see :mod:`markerfill.methods.base`)."""

from .base import EDGE_POLICIES, FillMethod, Filled, available_methods, get_method, method_class, register

__all__ = ["EDGE_POLICIES", "FillMethod", "Filled", "available_methods", "get_method", "method_class", "register"]
