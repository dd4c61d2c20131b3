"""The paper's scenarios and mixed-autonomy arrangements."""

from __future__ import annotations

import pytest

from simulate import evenly_mixed, paper_scenarios, scenario, segregated


@pytest.mark.parametrize("N, hdvs, label", [(6, 30, "6x15,1x30"), (6, 36, "6x14,1x36"),
                                            (8, 32, "8x11,1x32"), (8, 40, "8x10,1x40")])
def test_segregated(N, hdvs, label):
    arr = segregated(N, hdvs)
    assert arr.label == label and arr.size == 120 and arr.hdv_count == hdvs


def test_segregated_rejects_uneven_platoons():
    with pytest.raises(ValueError, match="do not form platoons"):
        segregated(8, 30)


@pytest.mark.parametrize("N, k, platoons, hdvs, last", [(6, 2, 15, 30, 2), (6, 3, 13, 42, 6),
                                                        (8, 5, 9, 48, 8), (8, 6, 9, 48, 0)])
def test_evenly_mixed(N, k, platoons, hdvs, last):
    arr = evenly_mixed(N, k)
    cav = [p for p in arr.platoons if p.cav]
    assert arr.size == 120 and arr.hdv_count == hdvs and len(cav) == platoons
    assert all(p.size == N for p in cav)
    # HDVs behind each platoon (entries run front to back)
    runs, count = [], None
    for p in arr.platoons:
        if p.cav:
            if count is not None:
                runs.append(count)
            count = 0
        else:
            count += 1
    runs.append(count)
    assert runs[:-1] == [k] * (platoons - 1) and runs[-1] == last


def test_paper_scenarios_are_complete_and_valid():
    scen = paper_scenarios()
    assert len(scen) == 22
    for s in scen.values():
        cfg = s.config()
        assert cfg.vehicles == 120 and cfg.L == 2640.0 and cfg.T == 4000.0
    assert scen["twoway-N4-td0.6+rd"].delay_noise is not None
    assert scenario("twoway-N4-td1.2").model.tau_f == 1.2
    with pytest.raises(ValueError, match="unknown scenario"):
        scenario("nope")
