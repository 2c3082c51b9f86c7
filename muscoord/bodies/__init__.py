"""MJCF of the monoped and biped (package data) and their compilation from a task config."""

from muscoord.bodies.model import BodyModel, compile_model, terrain_heights

__all__ = ["BodyModel", "compile_model", "terrain_heights"]
