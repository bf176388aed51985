"""Networks shipped with blightscout, installed with the package (see MODEL_CARD.md beside this file).

SIM_SYMPTOM_DETECTOR: the network a simulated inspection uses for `--detector model` when no other model is
configured: since issue 33, SIM_SYMPTOM_DETECTOR_V2. Trained on SIMULATED renders only; it has never seen a real
orchard image, so a field configuration must name its own model.
SIM_SYMPTOM_DETECTOR_V1: the first symptom segmenter (random trees 1000-1015).
SIM_SYMPTOM_DETECTOR_V2: v1 fine-tuned on far, crook-heavy SIMULATED renders (MODEL_CARD.md, "Version 2"):
on main 1d3a804, held-out trees 600-619, instance F1 +0.086 [+0.048, +0.124] over v1 (n = 20).
"""
from pathlib import Path

SIM_SYMPTOM_DETECTOR_V1 = Path(__file__).with_name("symptom_fcn_sim.onnx")
SIM_SYMPTOM_DETECTOR_V2 = Path(__file__).with_name("symptom_fcn_sim_v2.onnx")
SIM_SYMPTOM_DETECTOR = SIM_SYMPTOM_DETECTOR_V2
