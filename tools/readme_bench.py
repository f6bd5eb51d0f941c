"""Copy a bench run's summary, JSON and PNG charts into docs/bench and paste its summary into the README.

    .venv/bin/python tools/readme_bench.py out/bench_medium --command "python -m ilv_engine bench ..."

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


def main():
    p = argparse.ArgumentParser()
    p.add_argument("run", help="the bench's --out folder")
    p.add_argument("--command", required=True, help="the command that produced it (shown in the README)")
    p.add_argument("--code", default="", help="which code ran (a commit, shown in the README)")
    args = p.parse_args()
    with open(os.path.join(args.run, "bench.json")) as f:
        data = json.load(f)
    dest = os.path.join(ROOT, "docs", "bench")
    os.makedirs(dest, exist_ok=True)
    for old in glob.glob(os.path.join(dest, "*")):
        os.remove(old)
    shutil.copy(os.path.join(args.run, "bench.json"), dest)
    shutil.copy(os.path.join(args.run, "summary.md"), dest)
    charts = sorted(c for c in data.get("charts", []) if c.endswith(".png"))
    for c in charts:
        shutil.copy(os.path.join(args.run, c), dest)
    m = data["machine"]
    head = (f"Run started {data['started']} on this machine ({m['cpus']} cores, {m['platform']}, Python "
            f"{m['python']}, bpy {m['bpy']}; load average {m['load_average_start'][0]:.1f} at the start, "
            f"{m['load_average_end'][0]:.1f} at the end), `{args.command}`"
            + (f", code {args.code}" if args.code else "") + ". Every figure: `docs/bench/bench.json`; "
            "the summary: `docs/bench/summary.md`.")
    body = [BEGIN, head, "", data["summary_markdown"].strip(), ""]
    if data.get("notes"):
        body += ["Notes of the run:", ""] + [f"- {n}" for n in data["notes"]] + [""]
    body += [f"![{c[:-4]}](docs/bench/{c})" for c in charts] + [END]
    readme = os.path.join(ROOT, "README.md")
    with open(readme) as f:
        text = f.read()
    if BEGIN not in text or END not in text:
        raise SystemExit(f"README.md has no {BEGIN} ... {END} section")
    a, b = text.index(BEGIN), text.index(END) + len(END)
    with open(readme, "w") as f:
        f.write(text[:a] + "\n".join(body) + text[b:])
    print(f"docs/bench: {len(charts)} charts; README section replaced")


if __name__ == "__main__":
    main()
