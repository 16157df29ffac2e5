"""``khsim sweep``'s sweep files, grid expansion, presets and manifest (no runs)."""

from __future__ import annotations

import json

import pytest

from khsim.cli import main
from khsim.sweep.grid import _default_coordination, expand, fingerprint
from khsim.sweep.manifest import Manifest, check_state
from khsim.sweep.results import MEASURES
from khsim.sweep.spec import SweepError, load_sweep, parse_sweep


def _spec(**raw):
    base = {"scenarios": ["paper-table1"]}
    base.update(raw)
    return parse_sweep(base, "test.toml")


def test_expansion_order_counts_seed_templates_and_keys() -> None:
    spec = _spec(
        scenarios=["paper-table1", "clutter-10x5-s{seed}"],
        algorithms=["ipso-igsa", "igsa"],
        variants=["geodesic", "paper"],
        seeds={"from": 3, "count": 2},
        grid={"particles": [20, 50], "iterations": [10]},
    )
    runs = expand(spec)
    assert len(runs) == 2 * 2 * 2 * 2 * 1 * 2
    first = runs[0]
    assert (first.scenario, first.algorithm, first.variant, first.seed) == (
        "paper-table1",
        "ipso-igsa",
        "geodesic",
        3,
    )
    assert first.params == {"particles": 20, "iterations": 10}
    assert [r.seed for r in runs[:4]] == [3, 4, 3, 4]  # seeds innermost
    assert [r.params["particles"] for r in runs[:4]] == [20, 20, 50, 50]
    clutter = [r for r in runs if r.template.startswith("clutter")]
    assert {r.scenario for r in clutter} == {"clutter-10x5-s3", "clutter-10x5-s4"}
    assert [r.index for r in runs] == list(range(len(runs)))
    assert len({r.cell for r in runs}) == len(runs) // 2
    keys = [r.key for r in runs]
    assert len(set(keys)) == len(keys)
    assert [r.key for r in expand(spec)] == keys  # stable
    # The same run in another sweep has the same key (what --new reuses).
    other = expand(_spec(seeds=[4], grid={"particles": [50], "iterations": [10]}))
    match = [r for r in runs if r.scenario == "paper-table1" and r.seed == 4]
    match = [r for r in match if r.params["particles"] == 50 and r.algorithm == "ipso-igsa"]
    assert other[0].key == next(r.key for r in match if r.variant == "geodesic")
    assert fingerprint(spec) != fingerprint(_spec())


def test_a_geodesic_run_that_names_no_coordination_is_not_a_rules_run(monkeypatch) -> None:
    # spacetime replaced the rules as the geodesic default: the key of a run that names
    # no coordination says so, or a folder of rules runs would be resumed as today's
    from khsim.sweep import grid

    (plain,) = expand(_spec(variants=["geodesic"]))
    assert _default_coordination(plain) == "spacetime"
    monkeypatch.setattr(grid, "_default_coordination", lambda run: None)
    assert expand(_spec(variants=["geodesic"]))[0].key != plain.key  # the rules-era key
    # the paper variant kept its rules: its runs are keyed as before
    assert _default_coordination(expand(_spec(variants=["paper"]))[0]) is None


def test_scenario_files_travel_as_text_and_changes_change_keys(tmp_path) -> None:
    text = "[arena]\nwidth = 500\nheight = 500\n[[robot]]\nstart = [100, 100, 0]\n"
    (tmp_path / "maps").mkdir()
    (tmp_path / "maps" / "a.toml").write_text(text + "goal = [400, 400]\n")
    sweep = tmp_path / "s.toml"
    sweep.write_text('scenarios = ["maps/a.toml"]\n')
    run = expand(load_sweep(sweep))[0]
    assert run.payload["scenario"]["text"].endswith("goal = [400, 400]\n")
    assert run.payload["scenario"]["label"] == "maps/a.toml"
    (tmp_path / "maps" / "a.toml").write_text(text + "goal = [300, 400]\n")
    changed = expand(load_sweep(sweep))[0]
    assert changed.key != run.key
    assert fingerprint(load_sweep(sweep)) != fingerprint(_spec())


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('scenarios = ["paper-table1"]\nfoo = 1\n', "s.toml: foo: unknown key"),
        ("name = 'x'\n", "s.toml: scenarios: missing"),
        ('scenarios = ["paper-table1"]\nmode = "fast"\n', "s.toml: mode: 'fast' is not one of"),
        ('scenarios = ["nowhere"]\n', "s.toml: scenarios[0]: nowhere: name: not a file"),
        ('scenarios = ["clutter-5x5-s{run}"]\n', "scenarios[0]: unknown placeholder {run}"),
        ('scenarios = ["paper-table1"]\nalgorithms = ["abc"]\n', "algorithms[0]: 'abc' is not"),
        ('scenarios = ["paper-table1"]\nvariants = []\n', "variants: expected a non-empty list"),
        (
            'scenarios = ["paper-table1"]\nvariants = ["euclid"]\n',
            "variants[0]: 'euclid' is not one of geodesic, paper",
        ),
        (
            'mode = "hil"\nscenarios = ["paper-table1"]\ntransport = "tcp"\n',
            "transport: 'tcp' is not one of inproc, pty",
        ),
        ('scenarios = ["paper-table1"]\nseeds = { count = 0 }\n', "seeds.count: must be >= 1"),
        ('scenarios = ["paper-table1"]\nseeds = [1, 1]\n', "seeds[1]: seed 1 is listed twice"),
        ('scenarios = ["paper-table1"]\nseeds = [-1]\n', "seeds[0]: must be >= 0"),
        ('scenarios = ["paper-table1"]\nrecord = true\n', 's.toml: record: only in mode = "hil"'),
        ('scenarios = ["paper-table1"]\n[grid]\nparticle = [1]\n', "grid.particle: unknown"),
        ('scenarios = ["paper-table1"]\n[grid]\nparticles = 20\n', "grid.particles: expected a"),
        ('scenarios = ["paper-table1"]\n[grid]\nparticles = [2.5]\n', "expected an integer"),
        ('scenarios = ["paper-table1"]\n[grid]\nparticles = [0]\n', "particles[0]: must be >= 1"),
        ('scenarios = ["paper-table1"]\n[grid]\nweights = [[1, 2]]\n', "a list of 4 numbers"),
        ('scenarios = ["paper-table1"]\n[grid]\nturn_speed = [10]\n', "only in mode = 'hil'"),
        ('mode = "hil"\nscenarios = ["paper-table1"]\nvideo = true\n', "video: needs record"),
        ('scenarios = ["paper-table1"]\nname = \n', "s.toml: line 2: TOML syntax error"),
        ('scenarios = ["paper-table1"\n', "s.toml: end of file: TOML syntax error"),
    ],
)
def test_bad_sweep_files_are_one_line_errors(tmp_path, text: str, message: str) -> None:
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(SweepError) as err:
        load_sweep(path)
    assert str(err.value).startswith(str(path)) and message in str(err.value)


def test_cli_refuses_bad_input_with_exit_2_and_no_output(tmp_path, capsys) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('scenarios = ["paper-table1"]\n[grid]\nparticles = [0]\n')
    out = tmp_path / "out"
    assert main(["sweep", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("khsim: error: ") and "grid.particles[0]" in err
    assert err.count("\n") == 1 and not out.exists()
    assert main(["sweep", str(tmp_path / "none.toml"), "--out", str(out)]) == 2
    assert "no such file or built-in sweep" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_:
        main(["sweep", str(bad), "--cluster", "remote"])
    assert exit_.value.code == 2
    assert "expected local[:N]" in capsys.readouterr().err


def test_presets_are_khsim_paper_experiments() -> None:
    """The built-in sweeps run exactly ``khsim paper``'s jobs (same map, robots, seeds)."""
    from planner.paper import experiments as ex

    def sweep_jobs(name):
        out = set()
        for r in expand(load_sweep(name)):
            if r.template.startswith("clutter"):
                o, n = r.template[len("clutter-") : -len("-s{seed}")].split("x")
                out.add(("clutter", r.variant, r.algorithm, r.seed, int(n), int(o)))
            else:
                n = r.params.get("robots", 6)
                exp = "robots" if "robots" in r.params else "table1"
                out.add((exp, r.variant, r.algorithm, r.seed, n, 7))
        return out

    def paper(jobs):
        return {
            (j.experiment, j.variant, j.algorithm, j.seed, j.n_robots, j.n_obstacles) for j in jobs
        }

    assert sweep_jobs("paper-table1") == paper(ex.table1_jobs(30))
    assert sweep_jobs("paper-robots") == paper(ex.robots_jobs(30))
    assert sweep_jobs("paper-table8") == paper(ex.clutter_jobs(30))


def _row(error: str) -> dict:
    """A manifest row as ``make_row`` writes it (metrics only without an error)."""
    row = dict.fromkeys(MEASURES)
    row.update(scenario="empty", algorithm="ipso", variant="geodesic", seed=0, success=False)
    row.update(worker="h:1", khsim_version="0", error=error)
    if not error:
        row.update(collisions=0, steps=3, path_ratio=1.0, attpd=0.0, auttd=1.0, turns=0.0)
    return row


def _entry(key: str, final: bool, error: str) -> dict:
    extra = None if error else {"path_px": [1.0], "shortest_px": [1.0]}
    return {"key": key, "final": final, "row": _row(error), "extra": extra}


def test_manifest_drops_a_cut_line_and_final_rows_win(tmp_path) -> None:
    m = Manifest(tmp_path)
    m.append(_entry("a", False, "lost"))
    m.append(_entry("a", True, ""))
    m.append(_entry("a", False, "lost again"))
    m.append(_entry("b", True, ""))
    m.close()
    with open(m.path, "a") as fh:
        fh.write('{"key": "c", "fin')  # a write cut by a kill
    entries = Manifest(tmp_path).load()
    assert set(entries) == {"a", "b"} and entries["a"]["row"]["error"] == ""
    assert m.path.read_text().endswith("}\n")  # the cut line is gone, appends stay valid
    with open(m.path, "a") as fh:
        fh.write("not json\n")
    with pytest.raises(Exception, match="line 5: not a manifest entry"):
        Manifest(tmp_path).load()


def test_folder_of_another_sweep_is_refused_unless_new(tmp_path) -> None:
    assert check_state(tmp_path, {"seeds": [0]}, "aaaa", new=False) is False
    with pytest.raises(Exception, match=r"different sweep \(changed: seeds\); pass --new"):
        check_state(tmp_path, {"seeds": [0, 1]}, "bbbb", new=False)
    assert check_state(tmp_path, {"seeds": [0, 1]}, "bbbb", new=True) is True
    assert json.loads((tmp_path / "sweep.json").read_text())["fingerprint"] == "bbbb"
    other = tmp_path / "paper"
    other.mkdir()
    (other / "results.csv").write_text("experiment,seed\n")
    with pytest.raises(Exception, match="not a khsim sweep folder"):
        check_state(other, {}, "cccc", new=False)
