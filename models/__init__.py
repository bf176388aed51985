"""Networks shipped with blightscout, installed with the package (see MODEL_CARD.md beside this file).

SIM_SYMPTOM_DETECTOR: the symptom segmenter trained on SIMULATED renders only (random trees 1000-1015). It is the
network a simulated inspection uses for `--detector model` when no other model is configured; it has never
seen a real orchard image, so a field configuration must name its own model.
"""
from pathlib import Path

SIM_SYMPTOM_DETECTOR = Path(__file__).with_name("symptom_fcn_sim.onnx")
