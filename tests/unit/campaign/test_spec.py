"""The campaign file: every mistake is one line naming the key, the value and what is expected."""
from __future__ import annotations

import pytest

from ruvifist_hil import cli
from ruvifist_hil.campaign import cases
from ruvifist_hil.campaign.spec import CampaignError, loads_campaign

GOOD = "missions: [straight]\n"


@pytest.mark.parametrize("text, words", [
    ("missions: [straight]\nfactor: {}\n", ["unknown key 'factor'", "factors"]),
    ("name: x\n", ["missing key 'missions'"]),
    ("missions: [nowhere.plan]\n", ["missions[0]", "nowhere.plan"]),
    ("missions: [straight]\nfactors: {current_sped_mps: [0.1]}\n", ["unknown factor 'current_sped_mps'", "current_speed_mps"]),
    ("missions: [straight]\nfactors: {mass: {gauss: [1, 0.1]}}\n", ["factors.mass", "unknown form 'gauss'"]),
    ("missions: [straight]\nfactors: {mass: {uniform: [1.2, 0.8]}}\n", ["factors.mass.uniform", "low < high"]),
    ("missions: [straight]\nfactors: {mass: {normal: [1.0]}}\n", ["factors.mass.normal", "expected 2"]),
    ("missions: [straight]\nfactors: {current_speed_mps: [0.1, fast]}\n", ["factors.current_speed_mps[1]", "'fast'"]),
    ("missions: [straight]\nfactors: {supply_voltage_v: [9]}\n", ["factors.supply_voltage_v", "10 .. 20"]),
    ("missions: [straight]\nfactors: {fault_thruster: [9]}\n", ["factors.fault_thruster", "0 .. 8"]),
    ("missions: [straight]\nfactors: {fault_thruster: {uniform: [0, 8]}}\n", ["whole numbers", "choice"]),
    ("missions: [straight]\nfactors: {yaw_kp: [-1]}\n", ["yaw_kp (YAW_KP)", "0 .. 100000"]),
    ("missions: [straight]\nfactors: {yaw_kp: 60, YAW_KP: 70}\n", ["given twice"]),
    ("missions: [straight]\nsamples: 10\nfactors: {mass: [1.0, 1.1]}\n", ["'samples' is 10", "no factor is a distribution"]),
    ("missions: [straight]\nsamples: 0\n", ["'samples' is 0"]),
    ("missions: [straight]\nsuccess: {max_xtrack_m: 1}\n", ["success: unknown key 'max_xtrack_m'", "max_cross_track_m"]),
    ("missions: [straight]\nsuccess: {completed: yes please}\n", ["success.completed"]),
    ("missions: [straight\n", ["not valid YAML"]),
    # operator trial 7: each of these flew, every case a row "invalid case" or a failure
    ("missions: [straight]\nsuccess: {max_cross_track_m: -1}\n", ["success.max_cross_track_m", ">= 0"]),
    ("missions: [straight]\nfactors:\n  mass: 1.0\n  mass: 2.0\n", ["line 4", "'mass' is given twice"]),
    ("missions: [l_shap]\n", ["missions[0]", "'l_shap'", "packaged", "l_shape"]),
    ("missions: [l_shape]\nsamples: 1000000\nfactors: {current_speed_mps: [0, 0.1], mass: {normal: [1, 0.05]}}\n",
     ["2,000,000 cases", "at most 1,000,000"]),
])
def test_a_wrong_campaign_is_one_line_naming_it(text, words):
    with pytest.raises(CampaignError) as err:
        loads_campaign(text, source="c.yaml")
    message = str(err.value)
    assert "\n" not in message and message.startswith("c.yaml: ")
    for w in words:
        assert w in message


def test_a_mission_or_vehicle_file_the_cases_cannot_fly_is_refused_before_anything_runs(tmp_path):
    (tmp_path / "notplan.plan").write_text("garbage: [\n")
    (tmp_path / "empty.plan").write_text('{"fileType": "Plan", "version": 1, "mission": {"items": []}}')
    (tmp_path / "auv.yaml").write_text("rigid_body: {mass_kg: 10}\n")
    for text, words in [("missions: [notplan.plan]\n", ["missions[0]", "notplan.plan"]),
                        ("missions: [empty.plan]\n", ["missions[0]", "empty.plan"]),
                        ("missions: [straight]\nvehicle: auv.yaml\n", ["vehicle: ", "auv.yaml"]),
                        ("missions: [straight]\nvehicle: notplan.plan\n", ["vehicle: ", "not valid YAML"])]:
        with pytest.raises(CampaignError) as err:
            loads_campaign(text, tmp_path, source="c.yaml")
        message = str(err.value)
        assert "\n" not in message and message.startswith("c.yaml: "), message
        assert all(w in message for w in words), message


def test_the_command_refuses_a_wrong_file_with_status_2_and_creates_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("missions: [straight]\nfactors: {mas: [1.0]}\n")
    out = tmp_path / "out"
    assert cli.main(["sweep", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "unknown factor 'mas'" in err
    assert not out.exists()


def test_cases_are_a_grid_times_samples_and_each_depends_only_on_its_index():
    c = loads_campaign("missions: [straight, l_shape]\nsamples: 3\nseed: 9\nfactors:\n"
                       "  current_speed_mps: [0.0, 0.1]\n  mass: {normal: [1.0, 0.05]}\n"
                       "  yaw_kp: {choice: [60, 80]}\n")
    assert c.n_cases == 2 * 2 * 3
    all_cases = list(cases.all_cases(c))
    assert [k.mission for k in all_cases] == [0] * 6 + [1] * 6
    assert [k.values["current_speed_mps"] for k in all_cases[:6]] == [0.0] * 3 + [0.1] * 3
    assert len({k.values["mass"] for k in all_cases}) == 12  # every case its own draw
    assert {k.values["yaw_kp"] for k in all_cases} <= {60.0, 80.0}
    # the same case whatever was drawn before it, and another seed gives other draws
    assert cases.case(c, 7) == all_cases[7]
    other = loads_campaign("missions: [straight, l_shape]\nsamples: 3\nseed: 10\nfactors:\n"
                           "  current_speed_mps: [0.0, 0.1]\n  mass: {normal: [1.0, 0.05]}\n"
                           "  yaw_kp: {choice: [60, 80]}\n")
    assert cases.case(other, 7).values["mass"] != all_cases[7].values["mass"]
    assert cases.index_of(all_cases[7].case_id) == 7


def test_an_out_folder_with_other_files_is_refused_and_left_as_it_was(tmp_path, capsys):
    """Operator trial 7: --out at a folder of one's own wrote the campaign into it, and its rows
    were appended to a results.csv already there (another table's header, now corrupt)."""
    camp = tmp_path / "c.yaml"
    camp.write_text(GOOD)
    mine = tmp_path / "thesis"
    mine.mkdir()
    (mine / "results.csv").write_text("speed,ok\n0.1,1\n")
    assert cli.main(["sweep", str(camp), "--out", str(mine)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "not empty (results.csv)" in err and "holds no campaign" in err
    assert sorted(p.name for p in mine.iterdir()) == ["results.csv"]
    assert (mine / "results.csv").read_text() == "speed,ok\n0.1,1\n"
    # an empty folder, and one a killed start left (campaign.yaml, an empty parts/), are taken
    from ruvifist_hil.campaign.spec import loads_campaign
    from ruvifist_hil.campaign.store import Store

    for left in ([], ["campaign.yaml"]):
        folder = tmp_path / f"left{len(left)}"
        (folder / "parts").mkdir(parents=True)
        for name in left:
            (folder / name).write_text(GOOD)
        assert Store(folder).start(loads_campaign(GOOD), GOOD, False) == set()
        assert (folder / "campaign.json").exists()


def test_results_that_would_not_fit_on_the_disk_are_refused_with_the_estimate(tmp_path, capsys):
    from ruvifist_hil.campaign.store import disk_shortfall, estimate_bytes

    c = loads_campaign("missions: [straight]\nsamples: 1000\nfactors: {mass: {normal: [1, 0.05]}}\n")
    need = estimate_bytes(c)
    assert disk_shortfall(c, tmp_path, free=need) is None
    why = disk_shortfall(c, tmp_path / "new" / "out", free=need // 2)
    assert why.startswith("the results of 1,000 cases need about ") and "free" in why
    assert disk_shortfall(c, tmp_path / "new" / "out") is None  # this disk: the nearest folder that exists
