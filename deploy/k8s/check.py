#!/usr/bin/env python3
"""Offline checks of the Kubernetes manifests in deploy/k8s (no cluster needed).

What is validated:
- every built-in object (Service, StatefulSet, Deployment, HorizontalPodAutoscaler, ConfigMap)
  against the Kubernetes OpenAPI schemas of --k8s-version with kubernetes-validate in strict
  mode (unknown fields are errors);
- KEDA's ScaledObject against schemas/keda-scaledobject-v1alpha1.json (written from KEDA's
  documented fields; unknown fields refused), and its HPA behaviour block against the
  Kubernetes schema of HorizontalPodAutoscalerBehavior;
- references between them: autoscalers target the worker Deployment; Services select a pod
  template; the worker has a preStop hook and leaves its replica count to an autoscaler;
  the HPA's external metric is the one the prometheus-adapter rules define;
- with --metrics FILE (a scrape of a running master's /metrics): every reyes_* metric and
  every state label value the autoscaling queries use is one the master exports.
Exit status 1 on any failure, each one printed.
"""
import argparse
import json
import pathlib
import re
import sys

import jsonschema
import kubernetes_validate
import yaml

HERE = pathlib.Path(__file__).resolve().parent
BUILTIN_GROUPS = {"v1", "apps/v1", "autoscaling/v2", "batch/v1", "policy/v1", "networking.k8s.io/v1"}


def load_docs():
    docs = []
    for path in sorted(HERE.glob("*/*.yaml")):
        for doc in yaml.safe_load_all(path.read_text()):
            if doc:
                docs.append((path.relative_to(HERE), doc))
    return docs


def queries(docs):
    """(where, PromQL) of every query the autoscaling setups run."""
    out = []
    for path, d in docs:
        if d["kind"] == "ScaledObject":
            for t in d["spec"]["triggers"]:
                if t["type"] == "prometheus":
                    out.append((f"{path}: trigger", t["metadata"]["query"]))
        if d["kind"] == "ConfigMap" and "config.yaml" in d.get("data", {}):
            for r in yaml.safe_load(d["data"]["config.yaml"]).get("externalRules", []):
                out.append((f"{path}: adapter rule", r["metricsQuery"]))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--k8s-version", default="1.30.0")
    ap.add_argument("--metrics", type=pathlib.Path, help="a scrape of the master's /metrics")
    a = ap.parse_args()
    errors = []
    docs = load_docs()
    so_schema = json.loads((HERE / "schemas" / "keda-scaledobject-v1alpha1.json").read_text())
    checked = []
    for path, d in docs:
        what = f"{path}: {d.get('kind')}/{d.get('metadata', {}).get('name')}"
        try:
            if d.get("apiVersion") in BUILTIN_GROUPS:
                kubernetes_validate.validate(d, a.k8s_version, strict=True)
            elif d.get("kind") == "ScaledObject":
                jsonschema.validate(d, so_schema)
                behavior = d["spec"].get("advanced", {}).get("horizontalPodAutoscalerConfig", {}).get("behavior")
                if behavior is not None:
                    probe = {"apiVersion": "autoscaling/v2", "kind": "HorizontalPodAutoscaler", "metadata": {"name": "probe"},
                             "spec": {"scaleTargetRef": {"kind": "Deployment", "name": "x"}, "maxReplicas": 1, "behavior": behavior}}
                    kubernetes_validate.validate(probe, a.k8s_version, strict=True)
            else:
                errors.append(f"{what}: no schema for apiVersion {d.get('apiVersion')}")
                continue
            checked.append(what)
        except (jsonschema.ValidationError, kubernetes_validate.ValidationError) as e:
            errors.append(f"{what}: {e.message} at {'/'.join(str(p) for p in e.absolute_path)}")
        except Exception as e:  # a schema that cannot be found, a version not supported
            errors.append(f"{what}: {e}")

    by_kind = {}
    for _, d in docs:
        by_kind.setdefault(d["kind"], []).append(d)
    deployments = {d["metadata"]["name"]: d for d in by_kind.get("Deployment", [])}
    templates = [d["spec"]["template"]["metadata"]["labels"] for k in ("Deployment", "StatefulSet") for d in by_kind.get(k, [])]
    for d in by_kind.get("ScaledObject", []) + by_kind.get("HorizontalPodAutoscaler", []):
        ref = d["spec"]["scaleTargetRef"]
        if ref.get("kind", "Deployment") != "Deployment" or ref["name"] not in deployments:
            errors.append(f"{d['kind']}/{d['metadata']['name']}: targets {ref}, not a Deployment defined here")
    for s in by_kind.get("Service", []):
        sel = s["spec"]["selector"]
        if not any(all(t.get(k) == v for k, v in sel.items()) for t in templates):
            errors.append(f"Service/{s['metadata']['name']}: selector {sel} matches no pod template")
    worker = deployments.get("reyes-worker")
    if worker is None:
        errors.append("no Deployment reyes-worker")
    else:
        c = worker["spec"]["template"]["spec"]["containers"][0]
        if "preStop" not in c.get("lifecycle", {}):
            errors.append("the worker has no preStop hook (it must drain)")
        if worker["spec"].get("replicas") != 0:
            errors.append("the worker Deployment should start at 0 replicas and leave the count to its autoscaler")
    adapter_names = set()
    for cm in by_kind.get("ConfigMap", []):
        if "config.yaml" in cm.get("data", {}):
            cfg = yaml.safe_load(cm["data"]["config.yaml"])
            for r in cfg.get("externalRules", []):
                for key in ("seriesQuery", "metricsQuery", "name"):
                    if key not in r:
                        errors.append(f"adapter rule without {key}: {r}")
                adapter_names.add(r.get("name", {}).get("as"))
    for h in by_kind.get("HorizontalPodAutoscaler", []):
        for m in h["spec"].get("metrics", []):
            if m["type"] == "External" and m["external"]["metric"]["name"] not in adapter_names:
                errors.append(f"HPA external metric {m['external']['metric']['name']} is defined by no adapter rule")
    qs = queries(docs)
    if not qs:
        errors.append("no autoscaling query found")

    if a.metrics:
        text = a.metrics.read_text()
        families = set(re.findall(r"^# TYPE (\S+) ", text, re.M))
        series = text.splitlines()
        for where, q in qs:
            for name in set(re.findall(r"\breyes_[a-z_]+", q)):
                if name not in families:
                    errors.append(f"{where}: {name} is not a metric the master exports ({sorted(families)})")
                for values in re.findall(name + r'\{state=~"([^"]+)"\}', q):
                    for v in values.split("|"):
                        if not any(line.startswith(f'{name}{{state="{v}"}}') for line in series):
                            errors.append(f"{where}: {name}{{state=\"{v}\"}} is not exported")
        checked.append(f"{len(qs)} autoscaling queries against the scrape's {len(families)} metric families")

    for c in checked:
        print("ok  ", c)
    for e in errors:
        print("FAIL", e)
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
