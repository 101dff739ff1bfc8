"""tripod_scenario.sensors: the one sensor specification, read from a file every node shares."""
from dataclasses import fields

import pytest
import yaml

from tripod_scenario.sensors import BasePoseNoise, EncoderNoise, ImuNoise, SensorSpec

pytestmark = pytest.mark.core


def test_a_shared_parameter_file_may_hold_other_nodes_parameters(tmp_path):
    # noise.yaml is given to every node, so its `/**` entry may also carry parameters that
    # are not sensors (use_sim_time, a node's seed): from_yaml reads the sensors and leaves the
    # rest, while from_dict (the sensors mapping alone) still refuses an unknown key
    f = tmp_path / "shared.yaml"
    f.write_text(yaml.safe_dump({"/**": {"ros__parameters": {
        "use_sim_time": True, "seed": 4,
        "sensors": {"imu": {"rate_hz": 200.0}, "base_pose": {"enabled": False}}}}}))
    spec = SensorSpec.from_yaml(f)
    assert spec == SensorSpec(imu=ImuNoise(rate_hz=200.0),
                              base_pose=BasePoseNoise(enabled=False))
    with pytest.raises(ValueError, match="unknown parameter"):
        SensorSpec.from_dict({"imu": {"rate_hz": 200.0}, "seed": 4})


def test_errors_name_the_file_entry_and_the_parameter(tmp_path):
    # the parameters come from the `/**` entry; the message says so and names the parameter
    with pytest.raises(ValueError, match=r"^/\*\*: imu\.rate_hz must be a finite number > 0"):
        SensorSpec.from_dict({"imu": {"rate_hz": -1.0}})
    f = tmp_path / "bad.yaml"
    f.write_text(yaml.safe_dump({"/**": {"ros__parameters": {
        "sensors": {"encoders": {"velocity_std_rad_s": -0.1}}}}}))
    with pytest.raises(ValueError, match=r"^/\*\*: encoders\.velocity_std_rad_s must be"):
        SensorSpec.from_yaml(f)


@pytest.mark.parametrize("k", [0.0, -2.0, float("nan"), float("inf")])
def test_encoder_noise_scale_must_be_positive_and_says_so(k):
    with pytest.raises(ValueError, match="encoder noise scale must be a finite number > 0"):
        SensorSpec().with_encoder_noise_scale(k)


def test_noise_scale_scales_only_the_encoders_white_noise():
    base = SensorSpec(encoders=EncoderNoise(position_bias_std_rad=1e-4))
    s = base.with_encoder_noise_scale(3.0)
    assert s.encoders.position_std_rad == pytest.approx(3.0 * base.encoders.position_std_rad)
    assert s.encoders.velocity_std_rad_s == pytest.approx(3.0 * base.encoders.velocity_std_rad_s)
    assert s.encoders.position_bias_std_rad == base.encoders.position_bias_std_rad
    assert s.encoders.rate_hz == base.encoders.rate_hz
    assert (s.imu, s.base_pose) == (base.imu, base.base_pose)


def test_without_base_pose_disables_only_the_base_pose_sensor():
    base = SensorSpec(imu=ImuNoise(gyro_std_rad_s=0.02), base_pose=BasePoseNoise(rate_hz=50.0))
    s = base.without_base_pose()
    assert s.base_pose.enabled is False and base.base_pose.enabled is True
    assert s.base_pose == BasePoseNoise(enabled=False, rate_hz=50.0)
    assert (s.encoders, s.imu) == (base.encoders, base.imu)


@pytest.mark.parametrize("cls, prefix", [(EncoderNoise, "encoders"), (ImuNoise, "imu"),
                                         (BasePoseNoise, "base_pose")])
def test_every_noise_field_is_validated_under_its_own_name(cls, prefix):
    # every number of a sensor is checked: the rate > 0, every standard deviation >= 0; a zero
    # standard deviation (a perfect or bias-free sensor) is allowed, a zero rate is not
    for f in fields(cls):
        if f.name == "enabled":
            with pytest.raises(ValueError, match=f"{prefix}.enabled: must be a bool"):
                cls(enabled=1)
            continue
        with pytest.raises(ValueError, match=rf"^{prefix}\.{f.name} must be a finite number"):
            cls(**{f.name: -1.0})
        with pytest.raises(ValueError, match=rf"^{prefix}\.{f.name} "):
            cls(**{f.name: float("nan")})
        if f.name == "rate_hz":
            with pytest.raises(ValueError, match=rf"{prefix}\.rate_hz must be a finite number > 0"):
                cls(rate_hz=0.0)
        else:
            assert getattr(cls(**{f.name: 0.0}), f.name) == 0.0
