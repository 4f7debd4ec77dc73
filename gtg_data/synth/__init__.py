"""Scene synthesizer: procedural (or user) objects in clutter, ray-cast RGB-D frames, GraspNet file layout."""

from gtg_data.synth.config import SensorConfig, SynthConfig
from gtg_data.synth.dataset import Catalogue, synthesize, write_scene
from gtg_data.synth.shapes import FAMILIES, make_model

__all__ = ["FAMILIES", "Catalogue", "SensorConfig", "SynthConfig", "make_model", "synthesize", "write_scene"]
