"""Study: which reading of the paper's ambiguities reproduces Table III (README, "Our reading").

Runs E1-E6 in float64 under each alternative reading and prints status/steps/E_rg per
environment. Alternatives that need another formula (sign of v, hard gate, atan heading)
are :class:`iapf_jax.planner.Rules` passed to ``plan``. Usage: python benchmarks/ambiguities.py
"""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402

import iapf_jax as ia  # noqa: E402
from iapf_jax.planner import Rules  # noqa: E402

PROBLEMS = ia.load_paper_problems(dtype=jnp.float64)


# The alternative formulas, module-level so that each Rules is hashable and compiles once.
def literal_aux(fx, fy, rx, ry, params):
    """Eq 18 with the sign as printed: v = -F_rep,x sigmoid(F_y - n F_x)."""
    return -rx * jax.nn.sigmoid(fy - params.n_aux * fx)


def gate_aux(fx, fy, rx, ry, params):
    """A hard gate instead of the sigmoid: v = F_rep,x where F_y < n F_x, else 0."""
    return jnp.where(fy < params.n_aux * fx, rx, 0.0)


def atan_heading(fx, fy):
    """delta = atan(F_y / F_x) (eqs 10-11 read literally), not atan2."""
    d = jnp.arctan(fy / fx)
    return jnp.cos(d), jnp.sin(d)


def run_all(tag, params_of=lambda p: p.params, opts=None, rules=Rules()):
    opts = opts or ia.Options()
    cells = []
    for p in PROBLEMS:
        r = ia.plan(p.start, params_of(p), p.env, opts, rules=rules)
        cells.append(f"{ia.Status(int(r.status)).name[:5]:5s} {int(r.steps):5d} {float(r.e_rg):.4f}")
    print(f"{tag:36s} " + " | ".join(cells), flush=True)


def main():
    print(f"{'reading':36s} " + " | ".join(f"{p.name.upper():>5s} steps E_rg  " for p in PROBLEMS))
    run_all("ours (reproduces Table III)")
    r3 = lambda names: lambda p: p.params._replace(r=jnp.asarray(3.0)) if p.name in names else p.params  # noqa: E731
    run_all("r = 3 for E3-E6 (text)", r3({"e3", "e4", "e5", "e6"}))
    run_all("r = 3 for E4-E6 (Table I)", r3({"e4", "e5", "e6"}))
    run_all("n_adapt = n_aux", lambda p: p.params._replace(n_adapt=p.params.n_aux))
    run_all("no tol stop (tol = 1e-9)", lambda p: p.params._replace(tol=jnp.asarray(1e-9)), ia.Options(max_steps=20000))
    run_all("T-APF", opts=ia.Options(method="tapf"))
    run_all("I-APF without v", opts=ia.Options(aux=False))
    run_all("eq 22 as printed", opts=ia.Options(force="eq22"))
    run_all("literal sign of v (eq 18)", rules=Rules(aux=literal_aux))
    run_all("hard gate: v = F_rep,x if F_y<nF_x", rules=Rules(aux=gate_aux))
    run_all("atan(F_y/F_x) heading", rules=Rules(heading=atan_heading))
    run_all("atan heading, T-APF", opts=ia.Options(method="tapf"), rules=Rules(heading=atan_heading))


if __name__ == "__main__":
    main()
