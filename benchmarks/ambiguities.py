"""Study: which reading of the paper's ambiguities reproduces Table III (README, "Our reading").

Runs E1-E6 in float64 under each alternative reading and prints status/steps/E_rg per
environment. Alternatives that need another formula (sign of v, hard gate, atan heading)
swap one function of ``iapf_jax.planner`` for the duration of a run: a study script,
not an API. Usage: python benchmarks/ambiguities.py
"""

import contextlib

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402

import iapf_jax as ia  # noqa: E402
from iapf_jax import planner, reproduce  # noqa: E402

PROBLEMS = reproduce.load_paper_problems(dtype=jnp.float64)
_FORCES = planner._forces  # the step's eqs 16-19 (make_step and force_terms call it)


@contextlib.contextmanager
def swapped(name, fn):
    """Replaces ``planner.<name>`` by ``fn`` inside the block (and drops compiled code)."""
    old = getattr(planner, name)
    setattr(planner, name, fn)
    jax.clear_caches()
    try:
        yield
    finally:
        setattr(planner, name, old)
        jax.clear_caches()


def run_all(tag, params_of=lambda p: p.params, opts=None):
    opts = opts or ia.Options()
    cells = []
    for p in PROBLEMS:
        r = jax.jit(ia.plan, static_argnames="options")(p.start, params_of(p), p.env, opts)
        cells.append(f"{ia.Status(int(r.status)).name[:5]:5s} {int(r.steps):5d} {float(r.e_rg):.4f}")
    print(f"{tag:36s} " + " | ".join(cells), flush=True)


def _with_v(v_of):
    def forces(x, y, rx, ry, params, env, options):
        fx, fy, _, _ = _FORCES(x, y, rx, ry, params, env, options)
        v = v_of(fx, fy, rx, params)
        return fx, fy, v, fy + v

    return forces


def _atan_heading(fx, fy):
    d = jnp.arctan(fy / fx)
    return jnp.cos(d), jnp.sin(d)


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
    literal = _with_v(lambda fx, fy, rx, p: -rx * jax.nn.sigmoid(fy - p.n_aux * fx))
    with swapped("_forces", literal):
        run_all("literal sign of v (eq 18)")
    gate = _with_v(lambda fx, fy, rx, p: jnp.where(fy < p.n_aux * fx, rx, 0.0))
    with swapped("_forces", gate):
        run_all("hard gate: v = F_rep,x if F_y<nF_x")
    with swapped("_heading", _atan_heading):
        run_all("atan(F_y/F_x) heading")
        run_all("atan heading, T-APF", opts=ia.Options(method="tapf"))


if __name__ == "__main__":
    main()
