"""``pneumpc bench``: DVMPC solve-time benchmark (SPEC 5.4, SPEC 10.2)."""

from __future__ import annotations

import json

import click


@click.command("bench")
@click.option("--json", "as_json", is_flag=True, help="Print the figures as JSON on stdout.")
@click.option("--quick", is_flag=True, help="CI-sized run: 150 samples, Nm in {3, 5}, few Bonmin solves.")
@click.option("--no-bonmin", is_flag=True, help="Skip the CasADi + Bonmin comparison.")
@click.option("--circuit", type=click.Choice(["DPC", "VC", "both"], case_sensitive=False),
              default="both", show_default=True, help="Which circuit(s) to benchmark.")
@click.option("--no-mpc", is_flag=True, help="Skip the conventional MPC baseline's QP timings (SPEC 19).")
@click.option("--out", type=click.Path(dir_okay=False, writable=True), default=None,
              help="Also write the JSON to this file.")
def bench(as_json: bool, quick: bool, no_bonmin: bool, circuit: str, out: str | None,
          no_mpc: bool = False) -> None:
    """Time the DVMPC solvers on the problems of closed-loop runs on the plant.

    For DPC and VC and each (Nm, Ndelta) in (1,6), (2,3), (3,2), (3,3),
    (4,3), (5,3), (6,3): median, p99 and max solve time [ms] over the 750
    solves of the standard 7.5 s test, mean nodes, and whether the fast
    solver matched the exhaustive optimum wherever that was run; beside them
    the conventional MPC's OSQP solve times at horizons 10/20/40 ("mpc").
    Timings are wall clock: on a loaded machine they are upper bounds.
    """
    from pneumpc.bench.solve_time import run_benchmark

    circuits = ("DPC", "VC") if circuit.lower() == "both" else (circuit.upper(),)
    log = (lambda s: click.echo(s, err=True)) if as_json else click.echo
    res = run_benchmark(quick=quick, circuits=circuits, bonmin=not no_bonmin, mpc=not no_mpc, log=log)
    text = json.dumps(res, indent=2)
    if out:
        with open(out, "w") as fh:
            fh.write(text + "\n")
    if as_json:
        click.echo(text)
        return
    click.echo("")
    click.echo(f"{'circuit':7} {'Nm':>3} {'Nd':>3} {'Np':>3} {'solver':>10} {'median ms':>10} "
               f"{'p99 ms':>9} {'max ms':>9} {'max* ms':>9} {'nodes':>8} {'exact':>6}")
    for r in res["results"]:
        click.echo(f"{r['circuit']:7} {r['Nm']:3d} {r['Ndelta']:3d} {r['Np']:3d} {r['solver']:>10} "
                   f"{r['median_ms']:10.4f} {r['p99_ms']:9.4f} {r['max_ms']:9.4f} "
                   f"{r['best_of_repeats_max_ms']:9.4f} "
                   f"{r['mean_nodes']:8.0f} {str(r['exact']):>6}")
    click.echo("max* = max over problems of the best of repeated solves (compute-bound, "
               "without pre-emption by other jobs)")
    for r in res.get("mpc", []):  # conventional MPC, SPEC 19
        click.echo(f"{r['circuit']:7} MPC N={r['horizon']:3d} {'osqp':>10} {r['median_ms']:10.4f} "
                   f"{r['p99_ms']:9.4f} {r['max_ms']:9.4f}  iterations median {r['median_iter']:.0f}, "
                   f"failures {r['failures']}")
    if "bonmin" in res:
        click.echo(f"bonmin: {json.dumps(res['bonmin'])}")
    click.echo(f"machine: {json.dumps(res['machine'])}")
