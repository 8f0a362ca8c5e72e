"""Run every benchmark and write one JSON record and one Markdown report.

    python benchmarks/run.py [--quick] [--device D] [--out DIR]

Each script runs in its own interpreter (a clean GL context and kernel state), with
``--quick`` passed through for a smoke run; the sampling benchmark runs twice, around the
straight axis and the bent one. The report (``DIR/report.md``) holds each run's machine
line and table; ``DIR/results.json`` their raw records, by run; ``DIR/scaling.png`` the
scaling plot. Figures are as measured in this run; compare only figures from one run.
"""

import argparse
import json
import os
import pathlib
import subprocess
import sys

HERE = pathlib.Path(__file__).resolve().parent
SCRIPTS = ["bench_sampling.py", "bench_interpolation.py", "bench_adjustment.py", "bench_render.py",
           "bench_end_to_end.py", "bench_scaling.py", "bench_device.py"]
#: Each run: its name (its key in the results and its section), its script, the script's
#: own options, and the name of its record's file.
RUNS = [(script, script, [], script[:-3]) for script in SCRIPTS]
RUNS.insert(1, ("bench_sampling.py --axis bent", "bench_sampling.py", ["--axis", "bent"], "bench_sampling_bent"))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="every script at its smallest size")
    parser.add_argument("--device", default=None, help="Warp device passed to every script")
    parser.add_argument("--out", default=str(HERE / "results"), help="folder for report.md, results.json, scaling.png")
    parser.add_argument("--only", nargs="+", choices=SCRIPTS, help="run only these scripts")
    args = parser.parse_args(argv)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(HERE.parent), os.environ.get("PYTHONPATH", "")])}
    report, results, failed = [], {}, []
    for name, script, options, stem in RUNS:
        if args.only and script not in args.only:
            continue
        record = out / f"{stem}.json"
        cmd = [sys.executable, str(HERE / script), "--json", str(record), *options]
        cmd += ["--quick"] if args.quick else []
        cmd += ["--device", args.device] if args.device and script != "bench_render.py" else []
        cmd += ["--plot", str(out / "scaling.png")] if script == "bench_scaling.py" else []
        print(f"running {name} ...", file=sys.stderr, flush=True)
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=HERE)
        if proc.returncode != 0:
            failed.append(name)
            report.append(f"## {name}\n\nfailed (exit {proc.returncode}):\n\n```\n{proc.stderr[-2000:]}\n```\n")
            continue
        results[name] = json.loads(record.read_text(encoding="utf-8"))
        report.append(f"## {name}\n\n{proc.stdout.strip()}\n")
    (out / "report.md").write_text("\n".join(report), encoding="utf-8")
    (out / "results.json").write_text(json.dumps(results, indent=1), encoding="utf-8")
    print(f"wrote {out / 'report.md'} and {out / 'results.json'}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
