"""The export report (sim.rig.report / sim.physics.report) and the CLI's ``report`` command."""

import json

import pytest

from blender_hierneat.sim.cli import main
from blender_hierneat.sim.physics.report import export_report
from blender_hierneat.sim.rig.files import find_rig
from blender_hierneat.sim.rig.report import RigReport, pd_summary, rig_report
from blender_hierneat.sim.rig.spec import MergedBone, RigSpec


@pytest.fixture(scope="module")
def spec_with_merges():
    spec = RigSpec.load(find_rig())
    spec.merged_bones = [MergedBone("thigh.L.001", "thigh_l", "segment of 'thigh.L'"),
                         MergedBone("pelvis.L", "pelvis", "helper bone with no role of its own"),
                         MergedBone("pelvis.R", "pelvis", "helper bone with no role of its own"),
                         MergedBone("HeadTop_End", "head", "end leaf (a marker at the tip of a chain)")]
    return spec


def test_report_lists_bodies_dofs_merges_and_masses(spec_with_merges):
    r = rig_report(spec_with_merges, ["a warning"], {"simulated_s": 20.0, "upright_s": 20.0, "fell": False,
                                                     "warnings": {}})
    assert (r.bodies, r.dofs, len(r.merged)) == (16, 31, 4)
    assert abs(r.height - 1.75) < 0.01 and abs(sum(m.share for m in r.masses) - 1.0) < 1e-9
    assert r.headline() == "16 bodies, 31 DoFs, 4 bones merged, 70.0 kg, 1.75 m"
    assert r.merge_lines() == ["thigh_l <- thigh.L.001 (segment of 'thigh.L')",
                               "pelvis <- pelvis.L, pelvis.R (helper bone with no role of its own)",
                               "head <- HeadTop_End (end leaf (a marker at the tip of a chain))"]
    text = "\n".join(r.lines())
    assert "PD alone: stands 20 s" in text and "  thigh_l: 7.00 kg (10.0 %, thigh/left)" in text and "  a warning" in text
    assert RigReport.from_json(r.to_json()) == r


def test_pd_summary_says_what_failed():
    assert pd_summary(None) == "not checked"
    assert pd_summary({"fell": True, "upright_s": 2.9}) == "falls after 2.9 s"
    assert pd_summary({"fell": True, "upright_s": 1.05, "cause": "the left knee buckles"}) == \
        "falls after 1.05 s: the left knee buckles"
    assert pd_summary({"fell": False, "simulated_s": 20.0, "warnings": {"mjWARN_BADQACC": 3}}) == \
        "stands 20 s; MuJoCo warnings: mjWARN_BADQACC x3"
    assert pd_summary({"summary": "stands 20 s under PD"}) == "stands 20 s under PD"


def test_export_report_runs_the_pd_alone_check():
    r = export_report(RigSpec.load(find_rig()), seconds=2.0)
    assert r.pd_check["seconds"] == 2.0 and r.pd_check["stands"] is True      # physics.pd_check.RigCheck
    assert r.pd_check["excluded_pairs"] == [] and r.pd_check["failure"] is None
    assert r.pd_line() == "stands 2 s under PD alone"


def test_cli_report(tmp_path, spec_with_merges, capsys):
    path = tmp_path / "rig.json"
    spec_with_merges.save(str(path))
    assert main(["report", "--rig", str(path), "--seconds", "1", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["bodies"] == 16 and d["merged"][1] == {"bone": "pelvis.L", "body": "pelvis",
                                                     "reason": "helper bone with no role of its own"}
    assert main(["report", "--rig", str(path), "--seconds", "1"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("rig 'humanoid16': 16 bodies, 31 DoFs, 4 bones merged") and "merged bones:" in out
    assert main(["report", "--rig", str(tmp_path / "missing.json")]) == 2
    assert "missing.json" in capsys.readouterr().err
