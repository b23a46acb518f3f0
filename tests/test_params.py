"""Parameter profiles: inheritance, overrides, and a clear error naming file and key for bad input."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from rfstudy.core.params import PARAMS_DIR, ParamsError, load, parse_overrides

REPO = Path(__file__).resolve().parent.parent


def write(tmp_path, text, name="bad.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_profiles_load_and_inherit():
    paper, quick, ci = load("paper"), load("quick"), load("ci")
    assert paper.system.n_blocks == 5000 and paper.system.n_train_blocks == 400
    assert paper.ddpm.n_samples == 128 and paper.ddpm.n_steps == 200 and paper.ddpm.hidden == 512
    assert paper.system.tx_power_dbm == 43.0 and paper.system.noise_power_dbm == -90.0
    assert paper.vae.latent_dim == 128 and paper.vae.hidden == 256
    # quick/ci override only what they change: untouched keys come from paper.yaml
    assert quick.system.carrier_hz == paper.system.carrier_hz
    assert ci.scene.types.drone.glint_db == paper.scene.types.drone.glint_db
    assert (quick.profile, ci.profile) == ("quick", "ci")
    assert abs(paper.wavelength - 299_792_458.0 / 28e9) < 1e-15
    assert abs(paper.tx_power_w - 10 ** 1.3) < 1e-9


def test_overrides_and_digest():
    base = load("ci")
    p = load("ci", **{"system.n_blocks": 30}, scene__n_targets=2)
    assert p.system.n_blocks == 30 and p.scene.n_targets == 2
    assert p.digest() != base.digest() and load("ci").digest() == base.digest()
    assert parse_overrides("a.b=1; c=[3, 9]; d=1e-3") == {"a.b": 1, "c": [3, 9], "d": 1e-3}
    assert base.with_overrides(**{"system.n_blocks": 30}).system.n_blocks == 30


def test_override_files_do_not_copy_paper():
    """quick.yaml and ci.yaml are overrides, not copies: each key they set differs from paper's."""
    import yaml

    from rfstudy.core.params import leaves

    paper = yaml.safe_load((PARAMS_DIR / "paper.yaml").read_text())
    flat = dict(leaves(paper))
    for name in ("quick", "ci"):
        data = yaml.safe_load((PARAMS_DIR / f"{name}.yaml").read_text())
        for key, value in leaves(data):
            if key in ("inherit", "profile"):
                continue
            assert flat[key] != value, f"{name}.yaml repeats paper's {key}"


@pytest.mark.parametrize("text, key", [
    ("inherit: paper\nsystem:\n  n_txx: 4\n", "system.n_txx"),               # misspelled key
    ("inherit: paper\nfoo: 1\n", "foo"),                                      # unknown key
    ("inherit: paper\nsystem:\n  n_tx: many\n", "system.n_tx"),               # wrong type
    ("inherit: paper\nsystem:\n  n_tx: 4.5\n", "system.n_tx"),                # float for an int
    ("inherit: paper\nscene:\n  n_targets: 0\n", "scene.n_targets"),          # Q < 1
    ("inherit: paper\nscene:\n  q_values: [3, 0]\n", "scene.q_values"),      # a Q < 1 in the list
    ("inherit: paper\nsystem:\n  n_train_blocks: 6000\n", "system.n_train_blocks"),  # L_train > L
    ("inherit: paper\nsystem:\n  r_min_m: 50.0\n", "system.r_min_m"),         # r_min >= R_cell
    ("inherit: paper\nsystem:\n  codebook_size: 4\n", "system.codebook_size"),  # codebook < M_s
    ("inherit: paper\nddpm:\n  sigma: exotic\n", "ddpm.sigma"),
    ("inherit: paper\nrun:\n  methods: [ddpm, magic]\n", "run.methods"),
    ("inherit: paper\nbeams:\n  policy: psychic\n", "beams.policy"),
])
def test_bad_values_name_file_and_key(tmp_path, text, key):
    path = write(tmp_path, text)
    with pytest.raises(ParamsError) as err:
        load(path)
    assert str(path) in str(err.value) and f"'{key}'" in str(err.value)
    assert err.value.key == key


def test_negative_power_in_watts_is_impossible_by_construction():
    """Powers are given in dBm, so any finite value is a positive power in watts; a non-number is rejected."""
    assert load("ci", **{"system.tx_power_dbm": -200.0}).tx_power_w > 0
    with pytest.raises(ParamsError, match="system.tx_power_dbm"):
        load("ci", **{"system.tx_power_dbm": "-5 W"})


def test_missing_file_and_invalid_yaml(tmp_path):
    with pytest.raises(ParamsError, match="no such parameter file"):
        load(tmp_path / "nope.yaml")
    with pytest.raises(ParamsError, match="no such parameter file"):
        load("no_such_profile")
    bad = write(tmp_path, "system: [1, 2\n")
    with pytest.raises(ParamsError, match="invalid YAML") as err:
        load(bad)
    assert str(bad) in str(err.value)
    with pytest.raises(ParamsError, match="mapping"):
        load(write(tmp_path, "- 1\n- 2\n", "list.yaml"))


def test_override_errors_name_the_key():
    with pytest.raises(ParamsError, match="'system.n_beams'"):
        load("paper", **{"system.n_beams": 64})
    with pytest.raises(ParamsError, match="'vae.latent'"):
        load("paper", **{"vae.latent": 3})


def test_inherit_relative_file(tmp_path):
    base = write(tmp_path, "inherit: ci\nsystem:\n  n_blocks: 40\n", "base.yaml")
    child = write(tmp_path, f"inherit: {base.name}\nscene:\n  n_targets: 2\n", "child.yaml")
    p = load(child)
    assert p.system.n_blocks == 40 and p.scene.n_targets == 2 and p.system.n_tx == 16


@pytest.mark.parametrize("args", [["check", "--set", "system.n_txx=3"],
                                  ["regenerate", "--params", "{bad}"],
                                  ["regenerate", "--profile", "no_such_profile"]])
def test_cli_one_line_error_no_traceback(tmp_path, args):
    bad = write(tmp_path, "inherit: paper\nsystem:\n  r_min_m: 80.0\n")
    args = [a.replace("{bad}", str(bad)) for a in args]
    res = subprocess.run([sys.executable, "-m", "rfstudy", *args], capture_output=True, text=True,
                         cwd=REPO, timeout=120)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in res.stderr


@pytest.mark.parametrize("key", sorted(__import__("rfstudy.core.params").core.params.CHOICES))
def test_every_option_is_checked_against_its_modules_values(key):
    """Each option's allowed values come from the module that uses them (rfstudy.core.params.CHOICES)."""
    from rfstudy.core.params import allowed

    known = allowed(key)
    assert known and all(isinstance(v, str) for v in known)
    paper = load("paper")
    value = paper.get_path(key)
    assert (set(value) if isinstance(value, list) else {value}) <= set(known)   # the defaults are allowed
    bad = ["no-such-value"] if isinstance(value, list) else "no-such-value"
    with pytest.raises(ParamsError, match=f"'{key}'.*no-such-value"):
        load("ci", **{key: bad})
