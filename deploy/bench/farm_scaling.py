#!/usr/bin/env python3
"""Farm scaling benchmark: N workers, each confined to a fixed CPU share by a cgroup v1 cpu quota.

For every scene and N it starts `reyes master` (unconfined, its CPU time measured) and N
`reyes worker --threads 1` processes, each in its own cgroup `cpu/reyes-bench-wK` with
`cpu.cfs_quota_us = share * cpu.cfs_period_us`, submits the scene, waits, and records (besides
efficiency, the "quota used": the workers' CPU seconds over N · share · TN, the share of their
quota the workers could use, which does not depend on how much work a CPU-second did that run):
  T_N (job wall time), efficiency T_1 / (N * T_N), master CPU share of all CPU used,
  junk bytes, worker peak RSS.
Scenes are rewritten into a scratch folder with the requested Format and bucket size (the
seed's set-up is 3200x2400 with 256x256 buckets).

Needs root (cgroup v1 at /sys/fs/cgroup/cpu). Writes a JSON file, a Markdown table and an SVG plot.

  deploy/bench/farm_scaling.py --reyes target/release/reyes --share 0.2 \
      --scene teapot=/work/shared/scenes/teapot/teapot_plastic.rib --size 3200x2400 --bucket 256
"""

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time

CG = "/sys/fs/cgroup/cpu"
TICKS = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid):
    """utime + stime of a process, in seconds (fields after the command name's ')')."""
    with open(f"/proc/{pid}/stat") as f:
        rest = f.read().rsplit(")", 1)[1].split()
    return (int(rest[11]) + int(rest[12])) / TICKS


def context_switches(pid):
    """Voluntary + involuntary context switches of a process's live threads (each one a wake-up
    or a preemption: what the master's CPU goes to when it has little work)."""
    total = 0
    for task in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{task}/status") as f:
                total += sum(int(l.split()[1]) for l in f if l.startswith(("voluntary_ctxt_switches", "nonvoluntary_ctxt_switches")))
        except FileNotFoundError:
            pass  # the thread ended
    return total


def make_cgroup(name, share, period_us=None):
    """A cgroup allowed `share` cores: `share * period` of CPU time per CFS period (the
    kernel's default period, 100 ms, unless `period_us` is given)."""
    path = os.path.join(CG, name)
    os.makedirs(path, exist_ok=True)
    if period_us and period_us * share < 1000:
        # The kernel's smallest quota is 1 ms: lengthen the period for small shares.
        period_us = int(1000 / share + 0.5)
    if period_us:
        # The kernel refuses a period shorter than the group's current quota: clear it first.
        with open(os.path.join(path, "cpu.cfs_quota_us"), "w") as f:
            f.write("-1")
        with open(os.path.join(path, "cpu.cfs_period_us"), "w") as f:
            f.write(str(period_us))
    with open(os.path.join(path, "cpu.cfs_period_us")) as f:
        period = int(f.read())
    with open(os.path.join(path, "cpu.cfs_quota_us"), "w") as f:
        f.write(str(int(period * share)))
    return path


def cgroup_throttled_s(path):
    """Seconds the group's tasks waited for quota (cgroup v1 cpu.stat throttled_time, ns)."""
    with open(os.path.join(path, "cpu.stat")) as f:
        stat = dict(line.split() for line in f if line.strip())
    return int(stat.get("throttled_time", 0)) / 1e9


def confine(cgroup, pid):
    with open(os.path.join(cgroup, "cgroup.procs"), "w") as f:
        f.write(str(pid))


def remove_cgroup(path):
    for _ in range(50):
        try:
            os.rmdir(path)
            return
        except OSError:
            time.sleep(0.1)


def prepare_scene(src, size, bucket, scratch):
    """Copies the scene's folder and rewrites Format and the bucket size of the scene file."""
    folder = os.path.dirname(os.path.abspath(src))
    dst_folder = os.path.join(scratch, "scene")
    shutil.copytree(folder, dst_folder, dirs_exist_ok=True, ignore=shutil.ignore_patterns("*.tif", "*.exr", "*.png"))
    w, h = size
    with open(src) as f:
        text = f.read()
    text, n = re.subn(r"^\s*Format\s+\d+\s+\d+\s+[\d.]+", f"Format {w} {h} 1", text, count=1, flags=re.M)
    if n == 0:
        text = f"Format {w} {h} 1\n" + text
    text = re.sub(r'^\s*Option\s+"limits"\s+"bucketsize".*$', "", text, flags=re.M)
    text = re.sub(r"^(\s*Format .*)$", r'\1\nOption "limits" "bucketsize" [%d %d]' % (bucket, bucket), text, count=1, flags=re.M)
    dst = os.path.join(dst_folder, os.path.basename(src))
    with open(dst, "w") as f:
        f.write(text)
    return dst


def job_field(text, pattern):
    m = re.search(pattern, text)
    return int(m.group(1)) if m else 0


def log_sink(log_dir, name):
    """Where a process's diagnostics go: a file under `log_dir` (JSON lines), or nowhere."""
    if not log_dir:
        return subprocess.DEVNULL
    os.makedirs(log_dir, exist_ok=True)
    return open(os.path.join(log_dir, name + ".jsonl"), "w")


def run_one(reyes, scene, n, share, scratch, master_args=(), log_dir=None, run_tag="", period_us=None):
    data = os.path.join(scratch, f"master-{n}")
    addr_file = os.path.join(scratch, f"addr-{n}")
    if os.path.exists(addr_file):
        os.remove(addr_file)
    shutil.rmtree(data, ignore_errors=True)
    env = dict(os.environ)
    env.pop("REYES_TOKEN", None)
    log_args = []
    if log_dir:
        # Per-bucket timeline: the master's lease events and the workers' bucket events.
        env["REYES_LOG"] = "info,reyes_master=debug,reyes_worker=debug"
        log_args = ["--log-format", "json"]
        log_dir = os.path.join(log_dir, f"{run_tag}n{n}")
    master = subprocess.Popen([reyes, "master", "--listen", "127.0.0.1:0", "--addr-file", addr_file, "--data-dir", data, *log_args, *master_args], env=env, stdout=subprocess.DEVNULL, stderr=log_sink(log_dir, "master"))
    while not os.path.exists(addr_file):
        time.sleep(0.02)
    url = "http://" + open(addr_file).read()
    env["REYES_MASTER"] = url
    workers, groups = [], []
    try:
        for k in range(n):
            g = make_cgroup(f"reyes-bench-w{k}", share, period_us)
            w = subprocess.Popen([reyes, "worker", "--threads", "1", "--name", f"w{k}", *log_args], env=env, stdout=subprocess.DEVNULL, stderr=log_sink(log_dir, f"w{k}"))
            confine(g, w.pid)
            workers.append(w)
            groups.append(g)
        # All workers connected before the clock starts.
        while True:
            out = subprocess.run([reyes, "workers"], env=env, capture_output=True, text=True).stdout
            if len(out.strip().splitlines()) - 1 >= n:
                break
            time.sleep(0.05)
        w_cpu0 = sum(cpu_seconds(w.pid) for w in workers)
        m_cpu0 = cpu_seconds(master.pid)
        m_ctx0 = context_switches(master.pid)
        t0 = time.monotonic()
        sub = subprocess.run([reyes, "submit", scene, "--wait", "-o", os.path.join(scratch, f"out-{n}.tif")], env=env, capture_output=True, text=True, cwd=scratch)
        wall = time.monotonic() - t0
        if sub.returncode != 0:
            raise RuntimeError(f"submit failed: {sub.stderr}")
        job_id = sub.stdout.split()[0]
        info = subprocess.run([reyes, "job", job_id], env=env, capture_output=True, text=True).stdout
        w_cpu = sum(cpu_seconds(w.pid) for w in workers) - w_cpu0
        throttled_s = sum(cgroup_throttled_s(g) for g in groups)
        m_cpu = cpu_seconds(master.pid) - m_cpu0
        m_ctx = context_switches(master.pid) - m_ctx0
        return {
            "n": n,
            "job_wall_s": job_field(info, r"wall (\d+) ms") / 1000.0,
            "client_wall_s": wall,
            "master_cpu_s": m_cpu,
            "workers_cpu_s": w_cpu,
            "master_cpu_share": m_cpu / max(m_cpu + w_cpu, 1e-9),
            "master_context_switches": m_ctx,
            "workers_throttled_s": throttled_s,
            "junk_bytes": job_field(info, r"grids(?: \(\d+ micropolygons\))?, (\d+) bytes"),
            "junk_micropolygons": job_field(info, r"\((\d+) micropolygons\)"),
            "prims_bytes": job_field(info, r"primitives sent \d+ \((\d+) bytes\)"),
            "reissued": job_field(info, r"re-issued (\d+)"),
            "stolen": job_field(info, r"stolen (\d+)"),
            "shared": job_field(info, r"shared (\d+)"),
            "joined_on_workers": job_field(info, r"joined on workers (\d+)"),
            "worker_peak_rss_mib": job_field(info, r"worker peak rss (\d+) MiB"),
            "period_us": int(open(os.path.join(groups[0], "cpu.cfs_period_us")).read()) if groups else None,
        }
    finally:
        for w in workers:
            w.kill()
            w.wait()
        master.kill()
        master.wait()
        for g in groups:
            remove_cgroup(g)


def efficiency(rs, r):
    """T1 / (N · TN) (scaled by the ratio of shares when N ran at another), with T1 from the same round as `r` (the machine's speed drifts between rounds);
    None when that round has no N = 1 run (`--workers 8` alone measures quota used only)."""
    one = next((q for q in rs if q["n"] == 1 and q.get("round", 0) == r.get("round", 0)), None)
    if one is None:
        return None
    # Cores given, not workers, when N ran at another share (`--share-at`).
    cores_ratio = r.get("share", 1.0) / one.get("share", 1.0)
    return one["job_wall_s"] / (r["n"] * cores_ratio * r["job_wall_s"])


def quota_used(r, share):
    """Utilization of the CPU given to the workers: work CPU seconds over N x share x T_N (the
    share is the run's own, `r["share"]`, when `--share-at` gave N its own)."""
    return r["workers_cpu_s"] / (r["n"] * r.get("share", share) * r["job_wall_s"])


def overhead(rs, r):
    """Work CPU seconds at N over work CPU seconds at N = 1 in the same round: what splitting the
    frame over N workers costs in extra work (junk re-dicing, parking, messages)."""
    c1 = next((q["workers_cpu_s"] for q in rs if q["n"] == 1 and q.get("round", 0) == r.get("round", 0)), None)
    return None if c1 is None else r["workers_cpu_s"] / c1


def svg_plot(results, path, share):
    """Efficiency (solid) and quota used (dashed) vs workers, one colour per scene (hand-written
    SVG: no plotting library needed). The scale grows past 1 when a value does."""
    W, H, L, B = 560, 360, 60, 50
    ns = sorted({r["n"] for rs in results.values() for r in rs})
    xmax = max(ns)
    colours = ["#c0392b", "#2471a3", "#229954", "#7d3c98"]
    series = []
    for name, rs in results.items():
        rows = sorted(rs, key=lambda r: (r["n"], r.get("round", 0)))
        eff = [(r["n"], e) for r in rows if (e := efficiency(rs, r)) is not None]
        used = [(r["n"], quota_used(r, share)) for r in rows]
        series.append((name, eff, used))
    top = max([1.1] + [v * 1.05 for _, eff, used in series for _, v in eff + used])
    x = lambda n: L + (W - L - 20) * (n - 1) / max(xmax - 1, 1)
    y = lambda e: H - B - (H - B - 20) * e / top
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" font-family="sans-serif" font-size="12">', f'<rect width="{W}" height="{H}" fill="white"/>']
    for k in range(int(top / 0.2) + 1):
        e = 0.2 * k
        out.append(f'<line x1="{L}" y1="{y(e):.1f}" x2="{W-20}" y2="{y(e):.1f}" stroke="#ddd"/><text x="{L-8}" y="{y(e)+4:.1f}" text-anchor="end">{e:.1f}</text>')
    for n in ns:
        out.append(f'<text x="{x(n):.1f}" y="{H-B+18}" text-anchor="middle">{n}</text>')
    out.append(f'<text x="{(W+L)/2}" y="{H-12}" text-anchor="middle">workers N</text>')
    out.append(f'<text x="16" y="{(H-B)/2}" transform="rotate(-90 16 {(H-B)/2})" text-anchor="middle">efficiency T1/(N·TN) (solid), quota used (dashed)</text>')
    for i, (name, eff, used) in enumerate(series):
        c = colours[i % len(colours)]
        for pts, dash in [(eff, ""), (used, ' stroke-dasharray="5,4"')]:
            xy = [(x(n), y(v)) for n, v in pts]
            out.append('<polyline fill="none" stroke="%s" stroke-width="2"%s points="%s"/>' % (c, dash, " ".join(f"{a:.1f},{b:.1f}" for a, b in xy)))
            for a, b in xy:
                out.append(f'<circle cx="{a:.1f}" cy="{b:.1f}" r="3" fill="{c}"/>')
        out.append(f'<text x="{L+10}" y="{H-B-10-16*(len(series)-1-i)}" fill="{c}">{name}</text>')
    out.append("</svg>")
    with open(path, "w") as f:
        f.write("\n".join(out))


def markdown(results, args):
    lines = ["| scene | N | share (cores) | T_N (s) | utilization | overhead | T1/(N·TN) | work CPU s | master CPU share | throttled s | junk bytes | re-issued | stolen | worker peak RSS (MiB) |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, rs in results.items():
        for r in sorted(rs, key=lambda r: (r.get("round", 0), r["n"])):
            eff = efficiency(rs, r)
            used = quota_used(r, args.share)
            ovh = overhead(rs, r)
            eff = "-" if eff is None else f"{eff:.3f}"
            ovh = "-" if ovh is None else f"{ovh:.3f}"
            lines.append(f"| {name} | {r['n']} | {r.get('share', args.share):g} | {r['job_wall_s']:.2f} | {used:.3f} | {ovh} | {eff} | {r['workers_cpu_s']:.2f} | {100*r['master_cpu_share']:.2f}% | {r['workers_throttled_s']:.1f} | {r['junk_bytes']} | {r['reissued']} | {r.get('stolen', '-')} | {r['worker_peak_rss_mib']} |")
    return "\n".join(lines)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--reyes", required=True)
    p.add_argument("--scene", action="append", required=True, help="name=path.rib")
    p.add_argument("--workers", default="1,2,4,8")
    p.add_argument("--share", type=float, default=0.2, help="CPU share per worker (cores)")
    p.add_argument("--size", default="3200x2400")
    p.add_argument("--bucket", type=int, default=256)
    p.add_argument("--out", default="scaling")
    p.add_argument("--master-arg", action="append", default=[], help="extra argument for reyes master (repeatable), e.g. --master-arg=--early-start=0")
    p.add_argument("--rounds", type=int, default=1, help="run the whole --workers list this many times, interleaved; each round's efficiency uses that round's own T1")
    p.add_argument("--log-dir", help="keep every process's JSON log (per-bucket timeline) under this folder")
    p.add_argument("--share-at", action="append", default=[], help="N=SHARE: another CPU share for that worker count (repeatable), e.g. --share-at 32=0.05")
    p.add_argument("--period-us", type=int, help="CFS period of the workers' groups (default: the kernel's, 100000); the quota stays share x period")
    args = p.parse_args()
    if not os.path.isdir(CG):
        sys.exit(f"{CG} not found: cgroup v1 cpu controller needed")
    size = tuple(int(v) for v in args.size.split("x"))
    share_at = {int(k): float(v) for k, v in (spec.split("=", 1) for spec in args.share_at)}
    results = {}
    for spec in args.scene:
        name, path = spec.split("=", 1)
        with tempfile.TemporaryDirectory(prefix="reyes-bench-") as scratch:
            scene = prepare_scene(path, size, args.bucket, scratch)
            results[name] = []
            for rnd in range(args.rounds):
                for n in [int(v) for v in args.workers.split(",")]:
                    tag = f"{name.replace(' ', '_')}-r{rnd}-"
                    share = share_at.get(n, args.share)
                    r = run_one(os.path.abspath(args.reyes), scene, n, share, scratch, args.master_arg, args.log_dir, tag, args.period_us)
                    r["round"] = rnd
                    r["share"] = share
                    print(json.dumps({"scene": name, **r}), flush=True)
                    results[name].append(r)
    with open(args.out + ".json", "w") as f:
        json.dump({"args": vars(args), "results": results}, f, indent=1)
    svg_plot(results, args.out + ".svg", args.share)
    with open(args.out + ".md", "w") as f:
        f.write(markdown(results, args) + "\n")
    print(markdown(results, args))


if __name__ == "__main__":
    main()
