"""Edges of the converted formats found by trying them as users do: broken measurement counts,
repeated OpenMVG observations, COLMAP-written NVM files, names COLMAP's text format cannot
hold, and folders whose file has another name."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import FIXTURES

from lcfact.cli import cli
from lcfact.errors import InputError, LcfactError
from lcfact.io import detect, read_scene
from lcfact.io.colmap.convert import model_from_scene
from lcfact.io.colmap.write import write_colmap

KERMIT = FIXTURES / "bundler-kermit" / "bundle" / "bundle.out"
FRAMES3 = FIXTURES / "nvm-frames3" / "test.nvm"
TURNTABLE = FIXTURES / "openmvg-turntable5" / "point_cloud.json"




@pytest.mark.parametrize("bad", ["nan", "inf", "1e300", "-3", "2.5"])
def test_bundler_measurement_count_is_checked(bad, tmp_path):
    lines = KERMIT.read_text().splitlines()
    n_cams = int(lines[1].split()[0])
    at = 2 + 5 * n_cams + 2  # a point: position, colour, then the view list
    tok = lines[at].split()
    lines[at] = " ".join([bad, *tok[1:]])
    path = tmp_path / "bundle.out"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError) as err:
        read_scene(path)
    assert err.value.line == at + 1
    assert "measurements" in err.value.message


@pytest.mark.parametrize("bad", ["nan", "1e300"])
def test_nvm_measurement_count_is_checked(bad, tmp_path):
    lines = FRAMES3.read_text().splitlines()
    at = next(i for i, ln in enumerate(lines) if len(ln.split()) >= 15)  # the first point
    tok = lines[at].split()
    tok[6] = bad
    lines[at] = " ".join(tok)
    path = tmp_path / "x.nvm"
    path.write_text("\n".join(lines) + "\n")
    res = CliRunner().invoke(cli, ["info", str(path)])
    assert res.exit_code == 2
    assert res.stderr.startswith(f"Error: {path}:{at + 1}: ")
    assert "Traceback" not in res.output


def test_openmvg_observation_given_twice_is_refused(tmp_path):
    doc = json.loads(TURNTABLE.read_text())
    obs = doc["structure"][0]["value"]["observations"]
    obs.append(json.loads(json.dumps(obs[0])))
    path = tmp_path / "sfm_data.json"
    path.write_text(json.dumps(doc, indent=4))
    with pytest.raises(InputError, match=r"structure\[0\]\.value\.observations\[3\]\.key: "
                                         r"view 0 given twice"):
        read_scene(path)


def test_nvm_with_absolute_pixels_gets_a_note(tmp_path):
    """COLMAP's ExportNVM writes absolute pixels: every measurement >= 0, flagged."""
    scene = read_scene(FRAMES3)
    assert not any("absolute pixels" in n for n in scene.source.notes)
    lines = FRAMES3.read_text().splitlines()
    out = []
    for ln in lines:
        tok = ln.split()
        if len(tok) >= 15:  # a point line: shift every measurement by +2000
            head, meas = tok[:7], tok[7:]
            for j in range(0, len(meas), 4):
                meas[j + 2] = repr(float(meas[j + 2]) + 2000)
                meas[j + 3] = repr(float(meas[j + 3]) + 2000)
            ln = " ".join(head + meas)
        out.append(ln)
    path = tmp_path / "colmap.nvm"
    path.write_text("\n".join(out) + "\n")
    assert any("absolute pixels" in n for n in read_scene(path).source.notes)


def test_text_output_refuses_names_with_spaces(tmp_path):
    scene = read_scene(FRAMES3)
    model = model_from_scene(scene, scene.source.point_rgb)
    model = type(model)(**{**model.__dict__, "image_name": ("a b.jpg",) + model.image_name[1:]})
    with pytest.raises(LcfactError, match=r"image name 'a b.jpg' holds white space"):
        write_colmap(model, scene.points, np.zeros(scene.num_tracks), tmp_path / "t",
                     binary=False)
    assert not (tmp_path / "t").exists()
    write_colmap(model, scene.points, np.zeros(scene.num_tracks), tmp_path / "b", binary=True)


def test_folders_find_their_file_by_content(tmp_path):
    shutil.copy(FRAMES3, tmp_path / "SCENE.NVM")
    assert detect(tmp_path) == "nvm"
    other = tmp_path / "o"
    other.mkdir()
    shutil.copy(TURNTABLE, other / "point_cloud.json")
    assert detect(other) == "openmvg"
    assert read_scene(other).num_observations == 180
