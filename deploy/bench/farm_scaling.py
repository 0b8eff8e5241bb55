#!/usr/bin/env python3
"""Farm scaling benchmark: N workers, each confined to a fixed CPU share by a cgroup v1 cpu quota.

For every scene and N it starts `reyes master` (unconfined, its CPU time measured) and N
`reyes worker --threads 1` processes, each in its own cgroup `cpu/reyes-bench-wK` with
`cpu.cfs_quota_us = share * cpu.cfs_period_us`, submits the scene, waits, and records:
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


def make_cgroup(name, share):
    path = os.path.join(CG, name)
    os.makedirs(path, exist_ok=True)
    with open(os.path.join(path, "cpu.cfs_period_us")) as f:
        period = int(f.read())
    with open(os.path.join(path, "cpu.cfs_quota_us"), "w") as f:
        f.write(str(int(period * share)))
    return path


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


def run_one(reyes, scene, n, share, scratch, master_args=()):
    data = os.path.join(scratch, f"master-{n}")
    addr_file = os.path.join(scratch, f"addr-{n}")
    env = dict(os.environ)
    env.pop("REYES_TOKEN", None)
    master = subprocess.Popen([reyes, "master", "--listen", "127.0.0.1:0", "--addr-file", addr_file, "--data-dir", data, *master_args], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    while not os.path.exists(addr_file):
        time.sleep(0.02)
    url = "http://" + open(addr_file).read()
    env["REYES_MASTER"] = url
    workers, groups = [], []
    try:
        for k in range(n):
            g = make_cgroup(f"reyes-bench-w{k}", share)
            w = subprocess.Popen([reyes, "worker", "--threads", "1", "--name", f"w{k}"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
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
        t0 = time.monotonic()
        sub = subprocess.run([reyes, "submit", scene, "--wait", "-o", os.path.join(scratch, f"out-{n}.tif")], env=env, capture_output=True, text=True, cwd=scratch)
        wall = time.monotonic() - t0
        if sub.returncode != 0:
            raise RuntimeError(f"submit failed: {sub.stderr}")
        job_id = sub.stdout.split()[0]
        info = subprocess.run([reyes, "job", job_id], env=env, capture_output=True, text=True).stdout
        w_cpu = sum(cpu_seconds(w.pid) for w in workers) - w_cpu0
        m_cpu = cpu_seconds(master.pid) - m_cpu0
        return {
            "n": n,
            "job_wall_s": job_field(info, r"wall (\d+) ms") / 1000.0,
            "client_wall_s": wall,
            "master_cpu_s": m_cpu,
            "workers_cpu_s": w_cpu,
            "master_cpu_share": m_cpu / max(m_cpu + w_cpu, 1e-9),
            "junk_bytes": job_field(info, r"grids(?: \(\d+ micropolygons\))?, (\d+) bytes"),
            "junk_micropolygons": job_field(info, r"\((\d+) micropolygons\)"),
            "prims_bytes": job_field(info, r"primitives sent \d+ \((\d+) bytes\)"),
            "reissued": job_field(info, r"re-issued (\d+)"),
            "worker_peak_rss_mib": job_field(info, r"worker peak rss (\d+) MiB"),
        }
    finally:
        for w in workers:
            w.kill()
            w.wait()
        master.kill()
        master.wait()
        for g in groups:
            remove_cgroup(g)


def svg_plot(results, path):
    """Efficiency vs workers, one line per scene (hand-written SVG: no plotting library needed)."""
    W, H, L, B = 560, 360, 60, 50
    ns = sorted({r["n"] for rs in results.values() for r in rs})
    xmax = max(ns)
    colours = ["#c0392b", "#2471a3", "#229954", "#7d3c98"]
    x = lambda n: L + (W - L - 20) * (n - 1) / max(xmax - 1, 1)
    y = lambda e: H - B - (H - B - 20) * e / 1.1
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" font-family="sans-serif" font-size="12">', f'<rect width="{W}" height="{H}" fill="white"/>']
    for e in [0, 0.2, 0.4, 0.6, 0.8, 1.0]:
        out.append(f'<line x1="{L}" y1="{y(e):.1f}" x2="{W-20}" y2="{y(e):.1f}" stroke="#ddd"/><text x="{L-8}" y="{y(e)+4:.1f}" text-anchor="end">{e:.1f}</text>')
    for n in ns:
        out.append(f'<text x="{x(n):.1f}" y="{H-B+18}" text-anchor="middle">{n}</text>')
    out.append(f'<text x="{(W+L)/2}" y="{H-12}" text-anchor="middle">workers N</text>')
    out.append(f'<text x="16" y="{(H-B)/2}" transform="rotate(-90 16 {(H-B)/2})" text-anchor="middle">efficiency T1/(N·TN)</text>')
    for i, (name, rs) in enumerate(results.items()):
        t1 = next(r["job_wall_s"] for r in rs if r["n"] == 1)
        pts = [(x(r["n"]), y(t1 / (r["n"] * r["job_wall_s"]))) for r in sorted(rs, key=lambda r: r["n"])]
        c = colours[i % len(colours)]
        out.append('<polyline fill="none" stroke="%s" stroke-width="2" points="%s"/>' % (c, " ".join(f"{a:.1f},{b:.1f}" for a, b in pts)))
        for a, b in pts:
            out.append(f'<circle cx="{a:.1f}" cy="{b:.1f}" r="3" fill="{c}"/>')
        out.append(f'<text x="{L+10}" y="{20+16*(i+1)}" fill="{c}">{name}</text>')
    out.append("</svg>")
    with open(path, "w") as f:
        f.write("\n".join(out))


def markdown(results, args):
    lines = ["| scene | N | T_N (s) | efficiency | master CPU share | junk bytes | prims bytes | re-issued | worker peak RSS (MiB) |", "|---|---|---|---|---|---|---|---|---|"]
    for name, rs in results.items():
        t1 = next(r["job_wall_s"] for r in rs if r["n"] == 1)
        for r in sorted(rs, key=lambda r: r["n"]):
            eff = t1 / (r["n"] * r["job_wall_s"])
            lines.append(f"| {name} | {r['n']} | {r['job_wall_s']:.2f} | {eff:.3f} | {100*r['master_cpu_share']:.2f}% | {r['junk_bytes']} | {r['prims_bytes']} | {r['reissued']} | {r['worker_peak_rss_mib']} |")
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
    args = p.parse_args()
    if not os.path.isdir(CG):
        sys.exit(f"{CG} not found: cgroup v1 cpu controller needed")
    size = tuple(int(v) for v in args.size.split("x"))
    results = {}
    for spec in args.scene:
        name, path = spec.split("=", 1)
        with tempfile.TemporaryDirectory(prefix="reyes-bench-") as scratch:
            scene = prepare_scene(path, size, args.bucket, scratch)
            results[name] = []
            for n in [int(v) for v in args.workers.split(",")]:
                r = run_one(os.path.abspath(args.reyes), scene, n, args.share, scratch, args.master_arg)
                print(json.dumps({"scene": name, **r}), flush=True)
                results[name].append(r)
    with open(args.out + ".json", "w") as f:
        json.dump({"args": vars(args), "results": results}, f, indent=1)
    svg_plot(results, args.out + ".svg")
    with open(args.out + ".md", "w") as f:
        f.write(markdown(results, args) + "\n")
    print(markdown(results, args))


if __name__ == "__main__":
    main()
