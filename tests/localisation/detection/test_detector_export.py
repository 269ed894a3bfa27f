"""The shipped detector rebuilt from its ONNX file and exported again (the ``train`` extra)."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")
ort = pytest.importorskip("onnxruntime")

from localisation.detection.onnx import FLOAT_MODEL, OnnxDetector  # noqa: E402
from localisation.detection.training.export import EXPORT_HW, export_onnx, from_onnx  # noqa: E402
from tests.fixtures.frames import frame  # noqa: E402


def _run(path, x):
    return ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]).run(
        None, {"images": x}
    )[0]


def test_the_rebuilt_network_is_the_shipped_one(tmp_path):
    model = from_onnx(FLOAT_MODEL)
    x = np.random.default_rng(0).random((1, 3, *EXPORT_HW), dtype=np.float32)
    with torch.no_grad():
        model.export = True
        rebuilt = model(torch.from_numpy(x)).numpy()
    np.testing.assert_allclose(rebuilt, _run(FLOAT_MODEL, x), atol=1e-3)
    again = export_onnx(model, tmp_path / "again.onnx")  # same size: the same graph's numbers
    np.testing.assert_array_equal(_run(again, x), _run(FLOAT_MODEL, x))


def test_an_export_at_another_size_finds_the_same_fruit(tmp_path):
    square = export_onnx(from_onnx(FLOAT_MODEL), tmp_path / "square.onnx", imgsz=(320, 320))
    image = frame("eih").color
    boxes = {}
    for path in (FLOAT_MODEL, square):
        detector = OnnxDetector(path)
        boxes[detector.input_hw] = np.array([d.bbox_xyxy for d in detector.detect(image)])
    a, b = boxes[EXPORT_HW], boxes[(320, 320)]
    assert len(a) == len(b) == 2
    np.testing.assert_allclose(a[np.argsort(a[:, 0])], b[np.argsort(b[:, 0])], atol=4.0)


def test_an_input_that_is_not_a_stride_multiple_is_refused(tmp_path):
    with pytest.raises(ValueError, match="multiples of 32"):
        export_onnx(from_onnx(FLOAT_MODEL), tmp_path / "x.onnx", imgsz=(250, 320))
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("activation, neck", [("relu", 32), ("silu", 48)])
def test_either_activation_survives_the_round_trip(tmp_path, activation, neck):
    from localisation.detection.training.config import TrainConfig
    from localisation.detection.training.network import build_model

    model = build_model(TrainConfig(activation=activation, neck=neck))
    gen = torch.Generator().manual_seed(1)
    with torch.no_grad():  # batch norms that do something; the box biases stay equal (1.0),
        for m in model.modules():  # which the exporter shares through Identity nodes
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.copy_(torch.rand(m.num_features, generator=gen) * 0.2 - 0.1)
                m.running_var.copy_(torch.rand(m.num_features, generator=gen) + 0.5)
    path = export_onnx(model, tmp_path / "net.onnx")
    rebuilt = from_onnx(path)
    assert rebuilt.activation == activation
    x = np.random.default_rng(2).random((1, 3, *EXPORT_HW), dtype=np.float32)
    with torch.no_grad():
        rebuilt.export = True
        np.testing.assert_allclose(rebuilt(torch.from_numpy(x)).numpy(), _run(path, x), atol=1e-3)
