"""Procedures: presets load with guidance values; bad files fail naming the file and the key."""

import pytest

from weldsense.errors import ConfigError
from weldsense.weld.procedures import load_procedure, preset_names, procedure_for

GOOD = """
[procedure]
name = "my-proc"
process = "GMAW"

[travel_angle]
target = 10.0
low = 5.0
high = 15.0

[ctwd]
target = 15
low = 10
high = 20
weight = 2
"""


def test_presets_exist_and_hold_training_guidance():
    names = preset_names()
    for n in ("gtaw-flat-butt", "gtaw-fillet", "gmaw-flat-butt", "gmaw-fillet", "smaw-flat-butt"):
        assert n in names
    g = load_procedure("gmaw-flat-butt")
    assert g.process == "GMAW"
    assert (g.bands["travel_angle"].low, g.bands["travel_angle"].high) == (5.0, 15.0)
    assert g.bands["work_angle"].target == 90.0
    assert load_procedure("gmaw-fillet").bands["work_angle"].target == 45.0
    assert load_procedure("gtaw-fillet").bands["work_angle"].target == 45.0
    t = load_procedure("gtaw-flat-butt")
    assert 15.0 <= t.bands["travel_angle"].target <= 20.0
    assert (t.bands["ctwd"].low, t.bands["ctwd"].high) == (1.6, 3.2)
    assert (t.bands["travel_speed"].low, t.bands["travel_speed"].high) == (2.0, 5.0)
    assert (g.bands["travel_speed"].low, g.bands["travel_speed"].high) == (4.0, 10.0)
    assert (g.bands["ctwd"].low, g.bands["ctwd"].high) == (10.0, 20.0)
    s = load_procedure("smaw-flat-butt")
    assert s.bands["travel_angle"].target == -20.0  # drag
    for n in names:
        p = load_procedure(n)
        assert p.name == n and p.sources, n
        for b in p.bands.values():
            assert b.low <= b.target <= b.high


def test_every_preset_value_has_a_source_comment():
    from importlib import resources

    d = resources.files("weldsense.weld") / "procedures"
    for f in d.iterdir():
        if not f.name.endswith(".toml"):
            continue
        text = f.read_text()
        for line in text.splitlines():
            if line.startswith("[") and line.strip() != "[procedure]":
                assert "#" in line and any(k in line for k in ("Lincoln", "Miller", "AWS")), (
                    f.name,
                    line,
                )


def test_load_from_path_and_weights(tmp_path):
    p = tmp_path / "mine.toml"
    p.write_text(GOOD)
    proc = load_procedure(p)
    assert proc.name == "my-proc" and set(proc.bands) == {"travel_angle", "ctwd"}
    assert proc.bands["ctwd"].weight == 2.0
    assert load_procedure(str(p)).bands == proc.bands


@pytest.mark.parametrize(
    "old,new,key",
    [
        ("weight = 2", "wieght = 2", "ctwd.wieght"),
        ('process = "GMAW"', 'process = "GMAW"\ncolour = "red"', "procedure.colour"),
        ("[ctwd]", "[arc_lenght]", "arc_lenght"),
        ("high = 15.0", "high = 150.0", "travel_angle.high"),
        ("target = 10.0", "target = 20.0", "travel_angle"),
        ("low = 10", "low = -5", "ctwd.low"),
        ("weight = 2", 'weight = "heavy"', "ctwd.weight"),
        ('process = "GMAW"', 'process = "OFW"', "procedure.process"),
    ],
)
def test_bad_file_names_file_and_key(tmp_path, old, new, key):
    assert old in GOOD
    p = tmp_path / "bad.toml"
    p.write_text(GOOD.replace(old, new, 1))
    with pytest.raises(ConfigError) as exc:
        load_procedure(p)
    msg = str(exc.value)
    assert "bad.toml" in msg and key in msg


def test_not_toml_and_unknown_name(tmp_path):
    p = tmp_path / "x.toml"
    p.write_text("[travel_angle\ntarget = ")
    with pytest.raises(ConfigError, match="x.toml"):
        load_procedure(p)
    with pytest.raises(ConfigError, match="gtaw-flat-butt"):  # lists the presets
        load_procedure("no-such-procedure")


def test_procedure_for_process():
    assert procedure_for("GMAW").name == "gmaw-flat-butt"
    assert procedure_for("smaw").name == "smaw-flat-butt"
    assert procedure_for("GTAW", "fillet").name == "gtaw-fillet"


def test_relative_path_from_the_session_folder(tmp_path):
    (tmp_path / "procs").mkdir()
    (tmp_path / "procs" / "mine.toml").write_text(GOOD)
    assert load_procedure("procs/mine.toml", base_dir=tmp_path).name == "my-proc"
