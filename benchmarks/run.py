"""Run every benchmark and write one JSON record and one Markdown report.

    python benchmarks/run.py [--quick] [--device D] [--out DIR]

Each script runs in its own interpreter (a clean GL context and kernel state), with
``--quick`` passed through for a smoke run. The report (``DIR/report.md``) holds each
script's machine line and table; ``DIR/results.json`` their raw records; ``DIR/scaling.png``
the scaling plot. Figures are as measured in this run; compare only figures from one run.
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
    for script in args.only or SCRIPTS:
        record = out / f"{script[:-3]}.json"
        cmd = [sys.executable, str(HERE / script), "--json", str(record)]
        cmd += ["--quick"] if args.quick else []
        cmd += ["--device", args.device] if args.device and script != "bench_render.py" else []
        cmd += ["--plot", str(out / "scaling.png")] if script == "bench_scaling.py" else []
        print(f"running {script} ...", file=sys.stderr, flush=True)
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=HERE)
        if proc.returncode != 0:
            failed.append(script)
            report.append(f"## {script}\n\nfailed (exit {proc.returncode}):\n\n```\n{proc.stderr[-2000:]}\n```\n")
            continue
        results[script] = json.loads(record.read_text(encoding="utf-8"))
        report.append(f"## {script}\n\n{proc.stdout.strip()}\n")
    (out / "report.md").write_text("\n".join(report), encoding="utf-8")
    (out / "results.json").write_text(json.dumps(results, indent=1), encoding="utf-8")
    print(f"wrote {out / 'report.md'} and {out / 'results.json'}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
