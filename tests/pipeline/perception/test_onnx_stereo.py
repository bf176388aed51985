"""The ONNX Runtime stereo runner against a FoundationStereo-shaped graph with a known output."""
from __future__ import annotations

import numpy as np
import pytest

from pipeline.perception.errors import ModelContractError, ModelFileError
from pipeline.perception.onnx_stereo import OnnxStereoMatcher, OnnxStereoOptions

from .onnx_graphs import channel0_difference_stereo_graph


def pair(h, w):
    left = np.zeros((h, w, 3), np.uint8)
    right = np.zeros((h, w, 3), np.uint8)
    left[..., 0], left[..., 2] = 50, 90  # R = 50, B = 90
    right[..., 0], right[..., 2] = 20, 30
    return left, right


def test_rgb_order_and_known_disparity(tmp_path):
    model = channel0_difference_stereo_graph(tmp_path / "fs.onnx", (32, 48))
    m = OnnxStereoMatcher(OnnxStereoOptions(model_path=str(model), speckle_max_size_px=0))
    d = m.compute(*pair(32, 48))
    assert d.dtype == np.float32 and d.shape == (32, 48)
    np.testing.assert_array_equal(d, 30.0)  # R channel: 50 - 20
    m = OnnxStereoMatcher(OnnxStereoOptions(model_path=str(model), channel_order="BGR", speckle_max_size_px=0))
    np.testing.assert_array_equal(m.compute(*pair(32, 48)), 60.0)  # B channel first: 90 - 30


def test_other_resolution_is_resized_and_disparity_scaled(tmp_path):
    model = channel0_difference_stereo_graph(tmp_path / "fs.onnx", (32, 48))
    m = OnnxStereoMatcher(OnnxStereoOptions(model_path=str(model), speckle_max_size_px=0))
    d = m.compute(*pair(64, 96))  # twice the model's size: disparities double
    assert d.shape == (64, 96)
    np.testing.assert_allclose(d, 60.0)


def test_missing_model_and_wrong_io_are_clear_errors(tmp_path):
    with pytest.raises(ModelFileError, match="OnnxStereoMatcher.*missing.onnx.*does not exist"):
        OnnxStereoMatcher(OnnxStereoOptions(model_path=str(tmp_path / "missing.onnx")))
    bad = channel0_difference_stereo_graph(tmp_path / "bad.onnx", (32, 48), input_names=("im0", "im1"))
    with pytest.raises(ModelContractError, match=r"expected inputs 'left' and 'right'.*got inputs im0\[1, 3, 32, 48\]"):
        OnnxStereoMatcher(OnnxStereoOptions(model_path=str(bad)))
    bad = channel0_difference_stereo_graph(tmp_path / "bad2.onnx", (32, 48), output_name="disparity")
    with pytest.raises(ModelContractError, match=r"output 'disp'.*outputs disparity"):
        OnnxStereoMatcher(OnnxStereoOptions(model_path=str(bad)))
    not_onnx = tmp_path / "garbage.onnx"
    not_onnx.write_bytes(b"not a model")
    with pytest.raises(ModelFileError, match="cannot load model file"):
        OnnxStereoMatcher(OnnxStereoOptions(model_path=str(not_onnx)))
