"""The forest plot of a pooled fit (``janssen fit --pool NAME --out DIR``: ``runs_NAME.png``).

One row per run: the posterior mean of its value and its equal-tailed ``ci_prob``
interval; beside them the population: the interval of the population median (or mean,
for a signed parameter) as a dark band, and the interval where a *new* run's value
would fall (draws of ``Normal(NAME_pop_mean, NAME_pop_sd)`` on the pooled scale, per
posterior draw) as a light one. Runs far outside the light band would be surprising
to the fitted population; a light band much wider than the runs' spread says the
population sd is poorly known (few runs).
"""

import numpy as np

__all__ = ["forest_figure"]


def _population_draws(post, name, positive, rng):
    """Draws of a new run's value (the population predictive)."""
    m = np.asarray(post[f"{name}_pop_mean"], float).reshape(-1)
    s = np.asarray(post[f"{name}_pop_sd"], float).reshape(-1)
    z = rng.standard_normal(m.size)
    return np.exp(np.log(m) + s * z) if positive else m + s * z


def forest_figure(plt, spec, tree, name, ci_prob):
    """The forest plot of pooled parameter ``name`` (module docstring)."""
    # the parameter's prior (its sign), NumPy only
    from janssen.models.priors import prior_for

    post = tree["posterior"]
    labels = spec.pool.run_labels(name)
    draws = np.asarray(post[name], float).reshape(-1, len(labels))
    tail = (1 - ci_prob) / 2
    low, high = np.quantile(draws, [tail, 1 - tail], axis=0)
    mean = draws.mean(axis=0)
    y = np.arange(len(labels))[::-1]
    fig, ax = plt.subplots(figsize=(7.0, 1.2 + 0.42 * len(labels)))
    if f"{name}_pop_sd" in post:
        pct = f"{100 * ci_prob:g} %"
        new_run = _population_draws(post, name, prior_for(name).positive,
                                    np.random.default_rng(0))
        ax.axvspan(*np.quantile(new_run, [tail, 1 - tail]), color="C1", alpha=0.15,
                   label=f"a new run's {name} ({pct})")
        centre = np.asarray(post[f"{name}_pop_mean"], float).reshape(-1)
        ax.axvspan(*np.quantile(centre, [tail, 1 - tail]), color="C1", alpha=0.45,
                   label=f"population {'median' if prior_for(name).positive else 'mean'} "
                         f"({pct})")
    ax.errorbar(mean, y, xerr=[mean - low, high - mean], fmt="o", color="C0", capsize=3,
                label=f"each run: mean and {100 * ci_prob:g} % interval")
    ax.set_yticks(y, [str(label) for label in labels], fontsize=8)
    ax.set_xlabel(f"{name} [-]" if name.startswith(("mu_", "K")) else f"{name}")
    ax.set_ylim(-0.8, len(labels) - 0.2 + 0.6)
    ax.legend(fontsize=7, loc="upper right", framealpha=0.9)
    ax.set_title(f"{name} by run (partial pooling over {len(labels)} runs)"
                 if f"{name}_pop_sd" in post else f"{name} by run (no pooling)")
    fig.tight_layout()
    return fig
