"""Typed settings (rfstudy.core.settings): one frozen dataclass per section, generated from the
schema, validating itself when built from a profile or directly."""
import dataclasses
import pickle

import pytest

from rfstudy.core import params as P
from rfstudy.core import settings
from rfstudy.core.params import ParamsError, load


def test_every_section_of_a_profile_is_its_typed_class_with_the_schema_keys():
    ci, schema = load("ci"), P._schema()
    for name in settings.section_names():
        sec = getattr(ci, name)
        assert type(sec).__name__ == settings._class_name(name) and isinstance(sec, settings.Settings)
        assert list(sec) == list(schema[name])                       # keys: the schema's, in its order
        assert sec.to_dict() == ci.to_dict()[name]
        assert ci[name] is sec                                        # built once per Params
        for f in dataclasses.fields(sec):
            default = schema[name][f.name]
            if not isinstance(default, (dict, list)):
                assert f.type == type(default).__name__ and type(getattr(sec, f.name)) is type(default), f.name
    assert ci.scene.types.car.speed_mps == ci.scene.types["car"]["speed_mps"] == ci.get_path("scene.types.car.speed_mps")
    with pytest.raises(dataclasses.FrozenInstanceError):
        ci.cv.gate_prob = 0.5


def test_a_section_built_directly_has_the_paper_defaults_and_checks_itself():
    from rfstudy.core.settings import CvSettings, SystemSettings
    paper = load("paper")
    assert CvSettings() == paper.cv
    cv = CvSettings(gate_prob=0.99, gate_deg=3)
    assert cv.gate_prob == 0.99 and cv.gate_deg == 3.0 and isinstance(cv.gate_deg, float)
    with pytest.raises(ParamsError, match=r"<CvSettings>: key 'cv.gate_prob': must be in \(0, 1\]"):
        CvSettings(gate_prob=2.0)
    with pytest.raises(ParamsError, match="key 'cv.gate_deg': must be a number, got 'wide'"):
        CvSettings(gate_deg="wide")
    with pytest.raises(ParamsError, match="key 'cv.association': must be one of angle, mahalanobis"):
        CvSettings(association="nearest")          # the allowed values: the module that uses them
    with pytest.raises(ParamsError, match="key 'system.n_beams': M_s must be in"):
        SystemSettings(n_beams=64)                 # a relation inside the section (n_tx = 32)
    with pytest.raises(TypeError):
        CvSettings(gate_width=1.0)                 # not a key of the section


def test_relations_to_other_sections_are_checked_against_the_profile_tree():
    from rfstudy.core.settings import SceneSettings
    ci = load("ci")                                # n_rx = 16 there, 32 in the paper
    assert SceneSettings(q_values=[20]).q_values == [20]          # the paper's tree around it: 20 < 32
    with pytest.raises(ParamsError, match=r"ci.yaml \(overrides\): key 'scene.q_values': subspace methods need Q < n_rx"):
        load("ci", **{"scene.q_values": [3, 20]})
    with pytest.raises(ParamsError, match="key 'scene.q_values'"):
        settings.section("scene", {**ci.to_dict(), "scene": {**ci.to_dict()["scene"], "q_values": [20]}}, "t.yaml")


def test_sections_pickle_and_name_the_file_of_a_missing_key():
    ci = load("ci")
    again = pickle.loads(pickle.dumps(ci.ddpm_plus))
    assert again == ci.ddpm_plus and type(again) is type(ci.ddpm_plus)
    assert pickle.loads(pickle.dumps(ci)).ddpm_plus == ci.ddpm_plus
    with pytest.raises(AttributeError, match=r"no parameter 'cv.gate_width' \(from .*ci.yaml\)"):
        ci.cv.gate_width
