"""Bad input gets a RegistrationInputError with a clear message, for every method; configs validate."""

import numpy as np
import pytest
from registration_scene import scan_pair

from predator_ros.config import ConfigError
from predator_ros.registration import (
    DEFAULT_WEIGHTS,
    FpfhRansac,
    Gicp,
    IcpPointToPlane,
    PredatorRegistration,
    RegistrationConfig,
    RegistrationInputError,
    WeightsNotFoundError,
    register,
)
from predator_ros.registration.validation import validate_cloud

METHODS = [FpfhRansac, IcpPointToPlane, Gicp]


@pytest.fixture(scope="module")
def good():
    source, target, _ = scan_pair(seed=2, max_range=12.0)
    return source, target


def bad_clouds(good_cloud):
    nan = good_cloud.copy()
    nan[5, 1] = np.nan
    inf = good_cloud.copy()
    inf[7, 2] = np.inf
    one_voxel = np.random.default_rng(0).uniform(0.0, 0.2, size=(500, 3))
    return {
        "empty": (np.zeros((0, 3)), "0 points in the input"),
        "tiny": (good_cloud[:50], "50 points in the input"),
        "one voxel": (one_voxel, "after"),
        "nan": (nan, "NaN or inf"),
        "inf": (inf, "NaN or inf"),
        "2 columns": (good_cloud[:, :2], r"shape \(N, 3\)"),
        "xyzi": (np.hstack([good_cloud, good_cloud[:, :1]]), r"shape \(N, 3\)"),
        "flat": (good_cloud.ravel(), r"shape \(N, 3\)"),
        "strings": (np.array([["a", "b", "c"]] * 200), "real numbers"),
        "complex": (good_cloud.astype(complex), "real numbers"),
        "bool": (good_cloud > 0, "real numbers"),
        "ragged": ([[0.0, 1.0, 2.0], [1.0, 2.0]], "cannot convert|real numbers"),
        "none": (None, "real numbers|shape"),
    }


@pytest.mark.parametrize("method", METHODS)
def test_bad_clouds_raise_clear_errors(good, method):
    source, target = good
    for cloud, message in bad_clouds(source).values():
        with pytest.raises(RegistrationInputError, match=message):
            method().register(cloud, target)
        with pytest.raises(RegistrationInputError, match="target"):
            method().register(source, cloud)


@pytest.mark.parametrize(
    "init, message",
    [
        (np.eye(3), "4x4"),
        (np.full((4, 4), np.nan), "NaN"),
        (np.diag([2.0, 2.0, 2.0, 1.0]), "rigid"),
        (np.diag([1.0, 1.0, -1.0, 1.0]), "rigid"),  # a reflection
        ("identity", "real numbers"),
    ],
)
def test_bad_init_raises(good, init, message):
    source, target = good
    for method in METHODS:
        with pytest.raises(RegistrationInputError, match=message):
            method().register(source, target, init_T_target_source=init)


def test_input_error_is_a_value_error_and_float32_ints_are_accepted(good):
    assert issubclass(RegistrationInputError, ValueError)
    source, target = good
    result = IcpPointToPlane().register(source.astype(np.float32), target)
    assert result.T_target_source.dtype == np.float64
    integers = validate_cloud(np.arange(300).reshape(100, 3), "cloud")
    assert integers.dtype == np.float64 and integers[1, 0] == 3.0


def test_min_points_is_configurable(good):
    source, target = good
    small = source[:300]
    with pytest.raises(RegistrationInputError, match="need at least 1000"):
        IcpPointToPlane(RegistrationConfig(min_points=1000)).register(small, target)
    IcpPointToPlane(RegistrationConfig(min_points=10)).register(small, target)


def test_registrar_validates_before_running_the_network(good):
    source, target = good
    # Validation happens before the model is used, so any object stands in for it here.
    registrar = PredatorRegistration(model=_Unused(), config=RegistrationConfig())
    for cloud, message in bad_clouds(source).values():
        if message == "after":
            continue  # voxel count is known only after the model voxelises; see test_registration_predator
        with pytest.raises(RegistrationInputError, match=message):
            registrar.register(cloud, target)
        with pytest.raises(RegistrationInputError, match=message):
            registrar.encode(cloud)
    with pytest.raises(RegistrationInputError, match="4x4"):
        registrar.register(source, target, init_T_target_source=np.eye(3))


class _Unused:
    """A model that must never be called (inputs are rejected first)."""

    def eval(self):
        return self

    def __getattr__(self, name):
        raise AssertionError(f"model.{name} used although the input was invalid")


def test_missing_weights_give_a_file_not_found_error_with_a_hint(tmp_path):
    missing = tmp_path / "nope.pt"
    with pytest.raises(WeightsNotFoundError, match="predator-ros train") as error:
        PredatorRegistration(weights=missing)
    assert isinstance(error.value, FileNotFoundError) and str(missing) in str(error.value)
    assert DEFAULT_WEIGHTS.name == "predator_cpu_lean.pt" and DEFAULT_WEIGHTS.parent.name == "weights"
    with pytest.raises(ValueError, match="either model or weights"):
        PredatorRegistration(model=_Unused(), weights=missing)


def test_unknown_method_in_convenience_register(good):
    with pytest.raises(ValueError, match="fpfh_ransac"):
        register(*good, method="teaser")


@pytest.mark.parametrize(
    "field, value",
    [
        ("sampling", "best"),
        ("refinement", "icp"),
        ("num_samples", 2),
        ("ransac_n", 2),
        ("ransac_confidence", 1.0),
        ("ransac_distance", 0.0),
        ("edge_length_check", 1.5),
        ("voxel_size", -0.3),
        ("min_points", 2),
    ],
)
def test_config_rejects_out_of_range_values(field, value):
    with pytest.raises(ValueError, match=field):
        RegistrationConfig(**{field: value})


def test_config_yaml_round_trip_and_unknown_keys(tmp_path):
    path = tmp_path / "registration.yaml"
    path.write_text("registration:\n  sampling: topk\n  num_samples: 250\n  refinement: gicp\n")
    config = RegistrationConfig.from_yaml(path, section="registration")
    assert (config.sampling, config.num_samples, config.refinement) == ("topk", 250, "gicp")
    assert RegistrationConfig.from_dict(config.to_dict()) == config
    path.write_text("num_sample: 250\n")
    with pytest.raises(ConfigError, match="unknown key num_sample; known: sampling, num_samples"):
        RegistrationConfig.from_yaml(path)
