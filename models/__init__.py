"""Networks shipped with blightscout, installed with the package (see MODEL_CARD.md beside this file).

SIM_SYMPTOM_DETECTOR: the symptom segmenter trained on SIMULATED renders only (random trees 1000-1015). It is the
network a simulated inspection uses for `--detector model` when no other model is configured; it has never
seen a real orchard image, so a field configuration must name its own model.
SIM_SYMPTOM_DETECTOR_V2: the same network fine-tuned on far, crook-heavy SIMULATED renders (issue 33): far higher
recall, lower precision in the loop, not shown better in instance F1, so opt-in (MODEL_CARD.md, "Version 2").
"""
from pathlib import Path

SIM_SYMPTOM_DETECTOR = Path(__file__).with_name("symptom_fcn_sim.onnx")
SIM_SYMPTOM_DETECTOR_V2 = Path(__file__).with_name("symptom_fcn_sim_v2.onnx")
