"""Copy a bench run's summary, JSON and PNG charts into docs/bench and paste its summary into the README.

    .venv/bin/python tools/readme_bench.py out/bench_medium --command "python -m benchmarks.bench ..."
        [--code COMMIT] [out/bench_scaling --command "..." --code COMMIT ...]

Several runs (each with its own --command and --code, in order) are pasted one after the other;
each run's files go to docs/bench/<its folder name>/.

The README part between ``<!-- bench:begin -->`` and ``<!-- bench:end -->`` is replaced by the
run's date, machine, command, summary tables and chart links; the text around it (what the figures
mean, where the method loses) is written by hand.
"""
import argparse
import glob
import json
import os
import shutil

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BEGIN, END = "<!-- bench:begin -->", "<!-- bench:end -->"


def _run_section(run, command, code, dest_root):
    with open(os.path.join(run, "bench.json")) as f:
        data = json.load(f)
    name = os.path.basename(os.path.normpath(run))
    dest = os.path.join(dest_root, name)
    if os.path.isdir(dest):
        shutil.rmtree(dest)
    os.makedirs(dest)
    shutil.copy(os.path.join(run, "bench.json"), dest)
    shutil.copy(os.path.join(run, "summary.md"), dest)
    charts = sorted(c for c in data.get("charts", []) if c.endswith(".png"))
    for c in charts:
        shutil.copy(os.path.join(run, c), dest)
    m = data["machine"]
    rel = f"docs/bench/{name}"
    head = (f"**`{command}`** ({'partial run: ' if data.get('partial') else ''}started {data['started']}; "
            f"{m['cpus']} cores, {m['platform']}, Python {m['python']}, bpy {m['bpy']}; load average "
            f"{m['load_average_start'][0]:.1f} at the start, {m['load_average_end'][0]:.1f} at the end"
            + (f"; code {code}" if code else "") + f"). Every figure: `{rel}/bench.json`.")
    body = [head, "", data["summary_markdown"].strip(), ""]
    if data.get("notes"):
        body += ["Notes of the run:", ""] + [f"- {n}" for n in data["notes"]] + [""]
    body += [f"![{c[:-4]}]({rel}/{c})" for c in charts] + [""]
    return body, len(charts)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("runs", nargs="+", help="the bench's --out folders")
    p.add_argument("--command", action="append", required=True, help="the command of each run (README)")
    p.add_argument("--code", action="append", default=[], help="which code ran each (a commit, README)")
    args = p.parse_args()
    if len(args.command) != len(args.runs):
        raise SystemExit("give one --command per run")
    codes = args.code + [""] * (len(args.runs) - len(args.code))
    dest = os.path.join(ROOT, "docs", "bench")
    if os.path.isdir(dest):
        shutil.rmtree(dest)
    os.makedirs(dest)
    body, n = [BEGIN], 0
    for run, command, code in zip(args.runs, args.command, codes):
        part, k = _run_section(run, command, code, dest)
        body += part
        n += k
    body.append(END)
    readme = os.path.join(ROOT, "README.md")
    with open(readme) as f:
        text = f.read()
    if BEGIN not in text or END not in text:
        raise SystemExit(f"README.md has no {BEGIN} ... {END} section")
    a, b = text.index(BEGIN), text.index(END) + len(END)
    with open(readme, "w") as f:
        f.write(text[:a] + "\n".join(body) + text[b:])
    print(f"docs/bench: {n} charts from {len(args.runs)} runs; README section replaced")


if __name__ == "__main__":
    main()
