"""Command line: ``python -m rfstudy regenerate | check``.

``regenerate --profile NAME [--params FILE] [--out DIR] [--set KEY=VALUE ...]`` executes every
notebook of :data:`rfstudy.notebooks.NOTEBOOKS` in order with papermill and writes the executed
notebooks, tables and figures under DIR (default ``results/NAME/``). Bad parameters give a
one-line message and exit status 2, with no traceback; a failing notebook exits 1.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from rfstudy import notebooks as nbs
from rfstudy.params import ParamsError, load, parse_overrides

REPO = Path(__file__).resolve().parent.parent


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m rfstudy", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)

    def common(p):
        p.add_argument("--profile", default="quick", help="profile in params/ (ci | quick | paper)")
        p.add_argument("--params", default="", help="a YAML profile file; overrides --profile")
        p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override one parameter, e.g. --set system.reflectivity_offset_db=40")

    rg = sub.add_parser("regenerate", help="execute every notebook and regenerate every figure")
    common(rg)
    rg.add_argument("--out", default="", help="results folder (default results/<profile>/)")
    rg.add_argument("--only", action="append", default=[], help="run only these notebooks (name or prefix)")
    rg.add_argument("--force", action="store_true", help="recompute closed-loop runs even if cached")
    rg.add_argument("-p", "--notebook-param", action="append", default=[], metavar="NAME=VALUE",
                    help="set a notebook's own parameter (e.g. -p smooth_blocks=5) in every notebook that "
                         "declares it; see papermill --help-notebook notebooks/NN.ipynb")
    ck = sub.add_parser("check", help="validate a profile and print its parameter hash")
    common(ck)
    sub.add_parser("notebooks", help="list the ordered notebooks")
    return ap


def _overrides(sets: list[str]) -> str:
    return "; ".join(sets)


def regenerate(args) -> int:
    import papermill as pm

    overrides = _overrides(args.set)
    params = load(args.params or args.profile, **parse_overrides(overrides))
    out = Path(args.out) if args.out else REPO / "results" / params.profile
    (out / "notebooks").mkdir(parents=True, exist_ok=True)
    nb_params = parse_overrides("; ".join(args.notebook_param))
    reserved = {"profile", "params_file", "overrides", "out_dir"} & set(nb_params)
    if reserved:
        raise ParamsError("<command line>", sorted(reserved)[0], "set it with --profile/--params/--set/--out")
    todo = [nb for nb in nbs.existing() if not args.only or any(nb.name.startswith(o) for o in args.only)]
    print(f"regenerate: profile {params.profile} ({params.source}), hash {params.digest()}, "
          f"{len(todo)} notebook(s) -> {out}", flush=True)
    env_force = os.environ.get("RFSTUDY_FORCE")
    if args.force:
        # read by rfstudy.store: each run is recomputed once per token, so the notebooks of one
        # `regenerate --force` share the runs they recompute
        os.environ["RFSTUDY_FORCE"] = f"regenerate-{time.time_ns()}"
    try:
        for nb in todo:
            target = out / "notebooks" / f"{nb.name}.ipynb"
            tmp = target.with_name(f".tmp-{target.name}")  # papermill wants an .ipynb suffix
            t0 = time.perf_counter()
            declared = set(pm.inspect_notebook(str(nb.path)))
            extra = {k: v for k, v in nb_params.items() if k in declared}
            print(f"  {nb.name} ..." + (f" (with {extra})" if extra else ""), flush=True)
            try:
                pm.execute_notebook(
                    str(nb.path), str(tmp), kernel_name="python3", cwd=str(nb.path.parent),
                    progress_bar=False, log_output=False,
                    parameters={"profile": params.profile if not args.params else args.profile,
                                "params_file": str(Path(args.params).resolve()) if args.params else "",
                                "overrides": overrides, "out_dir": str(out.resolve()), **extra})
            except pm.PapermillExecutionError as exc:
                os.replace(tmp, target)
                print(f"error: notebook {nb.name} failed in cell {exc.exec_count}: {exc.ename}: "
                      f"{exc.evalue.splitlines()[0] if exc.evalue else ''} (executed copy: {target})",
                      file=sys.stderr)
                return 1
            os.replace(tmp, target)
            print(f"  {nb.name} done in {time.perf_counter() - t0:.1f} s", flush=True)
    finally:
        if env_force is None:
            os.environ.pop("RFSTUDY_FORCE", None)
    unused = set(nb_params) - set().union(*(set(pm.inspect_notebook(str(nb.path))) for nb in todo)) if todo else set()
    if unused:
        print(f"warning: no notebook declares {sorted(unused)}", file=sys.stderr)
    figs = sorted((out / "figures").glob("*.png")) if (out / "figures").exists() else []
    print(f"regenerate: {len(figs)} figure(s) in {out / 'figures'}")
    return 0


def main(argv: list[str] | None = None) -> int:
    from rfstudy.runtime import limit_threads

    limit_threads()
    args = _parser().parse_args(argv)
    try:
        if args.command == "regenerate":
            return regenerate(args)
        if args.command == "check":
            p = load(args.params or args.profile, **parse_overrides(_overrides(args.set)))
            print(f"{p.source}: ok (profile {p.profile}, hash {p.digest()})")
            return 0
        if args.command == "notebooks":
            for nb in nbs.NOTEBOOKS:
                print(f"{nb.name}{'' if nb.path.exists() else '  (missing)'}")
            return 0
    except ParamsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    return 0
