"""Invalid parameters: every executable with every kind of bad parameter, and the
command line's ``--params`` with a file that is not YAML."""

from __future__ import annotations

import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from hydro_experiments.faults.harness import Context, run_to_end, scenario
from hydro_experiments.faults.judging import first_line
from hydro_experiments.faults.results import Checks
from hydro_msgs_py import interface as hi

# ------------------------------------------------------------------ 10: invalid parameters
# executable: (module, base arguments, out of range, wrong type, not a choice)
_EXECUTABLES: dict[str, tuple[str, tuple[str, ...], tuple[str, str], tuple[str, str],
                              tuple[str, str]]] = {
    "plant_node": ("hydro_plant.node", (), ("duration", "-1.0"), ("seed", "abc"),
                   ("mode", "hydraulic")),
    "daq_node": ("hydro_daq.node", (), ("watchdog_timeout", "0.0"), ("watchdog_timeout", "fast"),
                 ("backend", "card")),
    "estimator_node": ("hydro_estimator.node", (), ("substeps", "0"), ("substeps", "many"),
                       ("clock", "wall")),
    "controller_node": ("hydro_controller.node", (), ("bandwidth", "-5.0"),
                        ("bandwidth", "fast"), ("law", "pid")),
    "reference_node": ("hydro_controller.reference_node", (), ("amplitude", "-0.01"),
                       ("frequency", "fast"), ("signal", "ramp")),
    "recorder_node": ("hydro_bag.recorder_node", ("bag",), ("flush_period", "-1.0"),
                      ("flush_period", "fast"), ("executor", "threads")),
    "player_node": ("hydro_bag.player_node", ("bag",), ("rate", "-1.0"),
                    ("rate", "fast"), ("executor", "threads")),
}
KINDS = ("out_of_range", "wrong_type", "not_a_choice", "unknown", "params_file_missing",
         "params_file_not_yaml", "ros_params_file_not_yaml")


def _tiny_bag(path: Path) -> Path:
    """A bag with one rod position message (what the player needs to start)."""
    from hydro_bag import BagWriter

    with BagWriter(path) as writer:
        writer.add_topic(hi.ROD_POSITION, hi.TOPIC_TYPES[hi.ROD_POSITION])
        writer.write(hi.ROD_POSITION, 1, hi.Messages().rod_position(0, 50.0))
    return path


def _unreadable_params(workdir: Path) -> tuple[Path, Path]:
    """A parameter file in ``workdir`` that is not YAML (written here) and one that does not
    exist."""
    not_yaml = workdir / "not_yaml.yaml"
    not_yaml.write_text("cylinder: [unclosed\n  stroke_mm: 100\n", encoding="utf-8")
    return not_yaml, workdir / "no_such_rig.yaml"


@scenario("invalid_parameters",
          "every executable x every kind of invalid parameter (out of range, wrong type, not "
          "a choice, unknown, params_file missing / not YAML, ROS --params-file not YAML): "
          "exit 2 with a message naming the parameter (or file) and what it accepts")
def invalid_parameters(ctx: Context, c: Checks) -> str:
    bad_yaml, missing = _unreadable_params(ctx.workdir)
    bag = _tiny_bag(ctx.workdir / "tiny_bag")
    cases = []
    for exe, (module, base, oor, wrong, choice) in _EXECUTABLES.items():
        for kind in KINDS:
            args: list[str] = []
            if "bag" in base:
                target = bag if exe == "player_node" else ctx.workdir / f"rec_{kind}"
                args += ["-p", f"bag:={target}"]
            if kind in ("out_of_range", "wrong_type", "not_a_choice"):
                name, value = {"out_of_range": oor, "wrong_type": wrong,
                               "not_a_choice": choice}[kind]
                args += ["-p", f"{name}:={value}"]
                expect = [f"parameter '{name}' = ", "allowed:"]
                if kind == "not_a_choice":
                    expect.append("one of ")
            elif kind == "unknown":
                args += ["-p", "no_such_parameter:=1"]
                expect = ["unknown parameter(s) 'no_such_parameter'", "allowed:"]
            elif kind == "params_file_missing":
                args += ["-p", f"params_file:={missing}"]
                expect = ["parameter 'params_file'", str(missing), "cannot be read", "allowed:"]
            elif kind == "params_file_not_yaml":
                args += ["-p", f"params_file:={bad_yaml}"]
                expect = ["parameter 'params_file'", str(bad_yaml), "not valid YAML", "allowed:"]
            else:
                args += ["--params-file", str(bad_yaml)]
                expect = ["--params-file", str(bad_yaml), "allowed:"]
            cases.append((exe, kind, [sys.executable, "-m", module, "--ros-args", *args],
                          expect))

    def run_case(case: tuple[str, str, list[str], list[str]]) -> dict[str, Any]:
        exe, kind, argv, expect = case
        done = run_to_end(argv, env=ctx.env, timeout=60)
        line = first_line(done.stderr, "error")
        ok = done.returncode == 2 and all(e in done.stderr for e in expect)
        return {"executable": exe, "kind": kind, "exit": done.returncode, "ok": ok,
                "message": line[:300]}

    with ThreadPoolExecutor(max_workers=3) as pool:
        outcomes = list(pool.map(run_case, cases))
    c.value("cases", outcomes)
    bad = [o for o in outcomes if not o["ok"]]
    for o in bad:
        c.check(False, f"{o['executable']} {o['kind']}: exit {o['exit']}: {o['message']}")
    c.check(len(outcomes) == len(_EXECUTABLES) * len(KINDS) and not bad,
            f"all {len(_EXECUTABLES)} executables x {len(KINDS)} kinds: exit 2, parameter "
            f"and allowed values named")
    example = next((o["message"] for o in outcomes if o["kind"] == "ros_params_file_not_yaml"),
                   "")
    return (f"{len(outcomes) - len(bad)}/{len(outcomes)} exited 2 naming the parameter and "
            f"what it accepts"
            + (f"; failed: {', '.join(o['executable'] + ' ' + o['kind'] for o in bad)}"
               if bad else "") + f"; e.g. {example[:200]}")


# ------------------------------------------------------------------ 11: CLI params not YAML
@scenario("cli_params_not_yaml",
          "`hydro launch --params FILE` / `hydro simulate --params FILE` with a file that is "
          "not YAML or does not exist: `error: ...` naming the file, exit 2, nothing "
          "started")
def cli_params_not_yaml(ctx: Context, c: Checks) -> str:
    bad, missing = _unreadable_params(ctx.workdir)
    common = ["--mode", "pump", "--reference", "step", "--duration", "1"]
    rows = []
    for label, path, needle in (("not YAML", bad, "not valid YAML"),
                                ("missing", missing, "cannot read")):
        work = ctx.workdir / f"launch_{label.replace(' ', '_')}"
        out = ctx.workdir / f"sim_{label.replace(' ', '_')}.npz"
        for command, argv, nothing in (
                ("launch", ["launch", *common, "--params", str(path), "--workdir", str(work)],
                 lambda w=work: not w.exists()),
                ("simulate", ["simulate", *common, "--params", str(path), "--out", str(out)],
                 lambda o=out: not o.exists())):
            done = ctx.hydro(*argv, timeout=60)
            err = done.stderr.strip()
            ok = (done.returncode == 2 and err.startswith("error: ") and str(path) in err
                  and needle in err and nothing())
            c.check(ok, f"hydro {command} --params ({label}): exit 2, error naming the file, "
                        f"nothing started")
            rows.append(f"{command} ({label}): exit {done.returncode}, "
                        f"{'nothing started' if nothing() else 'SOMETHING WAS STARTED'}: "
                        f"{err.splitlines()[0][:140] if err else ''}")
    return "; ".join(rows)

