"""Boom physics: the model (a base plus named effects), the registry, the arm.

The names below are imported from their submodules on first use (``longreach._lazy``):
importing ``physics.effects`` alone costs no pandas or scipy."""

from .._lazy import lazy_exports

__all__ = [
    "Effect", "Param", "Registry", "effect", "load_effects_file", "BoomModel", "Conditions",
    "default_registry", "load_model_file", "load_static_model", "make_registry", "save_model", "Arm",
]
__getattr__, __dir__ = lazy_exports(__name__, {
    **dict.fromkeys(["Effect", "Param", "Registry", "effect", "load_effects_file"], ".effects"),
    **dict.fromkeys(["BoomModel", "Conditions", "default_registry", "load_model_file", "load_static_model",
                     "make_registry", "save_model"], ".model"),
    "Arm": ".arm",
})
