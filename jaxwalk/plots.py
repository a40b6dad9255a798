"""Figures: angles over time and a stick-figure strip (matplotlib, no display).

A *segment* is one domain of one step: ``(step, domain index, ts (n,), xs (n, 2m))``
with absolute times; ``offsets[step]`` is the world position of that step's stance
contact.
"""

import re

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def unit_of(model, name: str) -> str:
    """``rad`` for a configuration angle of ``model`` (any domain's), else ``rad/s``."""
    return "rad" if any(name in c for c in model.table.coordinates) else "rad/s"


def _param_label(name: str, doc: str | None) -> str:
    """``name [unit]`` from a parameter's doc string (its last ``[...]``)."""
    units = re.findall(r"\[([^\]]+)\]", doc or "")
    return f"{name} [{units[-1]}]" if units else f"{name} [-]"


def _domain_legend(ax, model, used, **kw):
    from matplotlib.lines import Line2D

    ax.legend(handles=[Line2D([], [], color=f"C{i % 10}", lw=2, label=model.domain_names[i]) for i in sorted(used)],
              title="domain", fontsize=8, title_fontsize=8, **kw)


def angles(model, segments, path, title=""):
    """Angles (top, rad) and angular rates (bottom, rad/s) against time (s), by
    coordinate name; domain changes as dotted lines."""
    fig, (ax, axd) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    colours = {}
    for _, i, ts, xs in segments:
        names = model.table.coordinates[i]
        n = len(names)
        for j, name in enumerate(names):
            new = name not in colours
            c = colours.setdefault(name, f"C{len(colours) % 10}")
            ax.plot(ts, xs[:, j], color=c, label=name if new else None)
            axd.plot(ts, xs[:, n + j], color=c, label=f"d{name}/dt" if new else None)
        for a in (ax, axd):
            a.axvline(ts[0], color="0.7", lw=0.6, ls=":")
    ax.set_ylabel("angle [rad]")
    axd.set_ylabel("angular rate [rad/s]")
    axd.set_xlabel("time t [s] (dotted: domain changes)")
    for a in (ax, axd):
        a.legend(loc="upper right", fontsize=8, ncol=2)
    ax.set_title(title or f"{model.name}: angles")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def strip(model, p, segments, offsets, path, slope=0.0, frames_per_domain=3, title=""):
    """Stick figures along the walk at the world position of each step, in metres
    at equal aspect; colour = domain, later frames darker (time order)."""
    frames, used = [], set()
    for k, i, ts, xs in segments:
        for j in np.linspace(0, len(ts) - 1, frames_per_domain).astype(int):
            frames.append((np.asarray(model.skeleton(i, xs[j], p)) + offsets[k], i))
            used.add(i)
    allp = np.concatenate([f[0] for f in frames]) if frames else np.array([[-1.0, 0.0], [1.0, 1.0]])
    lo, hi = allp[:, 0].min() - 0.2, allp[:, 0].max() + 0.2
    ylo, yhi = min(allp[:, 1].min(), -np.tan(slope) * hi) - 0.1, allp[:, 1].max() + 0.1
    width = float(np.clip(3.0 * (hi - lo) / max(yhi - ylo, 1e-9), 4.0, 14.0))
    fig, ax = plt.subplots(figsize=(width, 3.6))
    for n, (pts, i) in enumerate(frames):
        ax.plot(pts[:, 0], pts[:, 1], "-o", ms=2, lw=1.2, color=f"C{i % 10}",
                alpha=0.25 + 0.75 * (n + 1) / len(frames))
    gx = np.array([lo, hi])
    ax.plot(gx, -np.tan(slope) * gx, color="k", lw=1)
    ax.set_aspect("equal")
    ax.set_xlim(lo, hi)
    ax.set_ylim(ylo, yhi)
    ax.set_xlabel("x [m] (walking towards +x)")
    ax.set_ylabel("height y [m]")
    if used:
        _domain_legend(ax, model, used, loc="upper left")
    ax.set_title(title or f"{model.name}: stick figures (fainter = earlier)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def spectrum(eigs, path, title=""):
    """Eigenvalues of the linearised step map against the unit circle; ``eigs`` is
    one list or ``{label: list}`` (e.g. before and after an optimisation)."""
    fig, ax = plt.subplots(figsize=(4, 4))
    t = np.linspace(0, 2 * np.pi, 200)
    ax.plot(np.cos(t), np.sin(t), color="0.6", lw=1)
    sets = eigs if isinstance(eigs, dict) else {None: eigs}
    for i, (label, e) in enumerate(sets.items()):
        ax.plot(np.real(e), np.imag(e), "xo+"[i % 3], color=f"C{(3 + i) % 10}", ms=8, label=label,
                mfc="none")
    if len(sets) > 1:
        ax.legend(fontsize=8)
    ax.set_aspect("equal")
    ax.set_xlabel("Re(eigenvalue) [-]")
    ax.set_ylabel("Im(eigenvalue) [-]")
    ax.set_title(title or "step-map eigenvalues")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def history(history: list, path, title="optimisation history"):
    """Objective, spectral radius and the tuned parameters (box coordinates) of each
    accepted iteration of ``jaxwalk optimize``."""
    acc = [h for h in history if h["accepted"]]
    it = [h["iteration"] for h in acc]
    fig, axs = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    axs[0].plot(it, [h["objective"] for h in acc], "o-", ms=3)
    axs[0].set_ylabel("objective")
    axs[1].plot(it, [h["spectral_radius"] for h in acc], "o-", ms=3, color="C3")
    axs[1].axhline(1.0, color="0.5", lw=1, ls="--")
    axs[1].set_ylabel("spectral radius")
    for k in acc[0]["params"] if acc else ():
        axs[2].plot(it, [h["u"][list(acc[0]["params"]).index(k)] for h in acc], label=k)
    axs[2].set_ylabel("parameter (box units)")
    axs[2].set_xlabel("iteration")
    axs[2].legend(fontsize=7, ncol=4)
    axs[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def bifurcation(branch, coordinate_names, path, title="", model=None, param_doc=None):
    """Along a branch: the fixed point's angles (rad), its rates (rad/s) and the
    spectral radius, stable points filled and unstable ones open; bifurcations as
    vertical bands. ``model`` tells angles from rates (default: names with ``d``
    after the first letters are rates); ``param_doc`` gives the parameter's unit."""
    v = np.asarray(branch.values)
    fig, (ax, axv, axr) = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    if len(v):
        zs = np.stack(branch.states)
        rho = np.array([np.max(np.abs(e)) for e in branch.eigenvalues])
        st = rho < 1
        for j, n in enumerate(coordinate_names[: zs.shape[1]]):
            angle = unit_of(model, n) == "rad" if model is not None else "d" not in n.split("_")[0][1:]
            a = ax if angle else axv
            (line,) = a.plot(v, zs[:, j], "-", lw=0.8, label=n)
            a.plot(v[st], zs[st, j], "o", ms=4, color=line.get_color())
            a.plot(v[~st], zs[~st, j], "o", ms=4, mfc="none", color=line.get_color())
        axr.plot(v, rho, "k-", lw=0.8)
        axr.plot(v[st], rho[st], "ko", ms=4, label="stable")
        axr.plot(v[~st], rho[~st], "ko", ms=4, mfc="none", label="unstable")
        axr.axhline(1.0, color="C3", lw=0.8, ls="--")
        axr.legend(fontsize=8)
    for b in branch.bifurcations:
        for a in (ax, axv, axr):
            a.axvspan(*sorted(b["between"]), color="C1", alpha=0.3)
        axr.annotate(b["type"], (np.mean(b["between"]), 1.0), fontsize=8, rotation=90, va="bottom")
    ax.set_ylabel("fixed point: angles [rad]")
    axv.set_ylabel("fixed point: rates [rad/s]")
    for a in (ax, axv):
        if a.get_legend_handles_labels()[1]:
            a.legend(fontsize=8, ncol=2)
    axr.set_ylabel("spectral radius [-]")
    axr.set_xlabel(_param_label(branch.param, param_doc) + " (filled: stable, open: unstable)")
    ax.set_title(title or f"continuation in {branch.param}: {branch.end}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def animate(model, p, segments, offsets, path, slope=0.0, fps=25, frames_per_domain=8):
    """A GIF of the walk: one frame per sample, the walker at its world position."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    frames = []
    for k, i, ts, xs in segments:
        for j in np.linspace(0, len(ts) - 1, frames_per_domain).astype(int):
            frames.append((np.asarray(model.skeleton(i, xs[j], p)) + offsets[k], i, float(ts[j])))
    allx = np.concatenate([f[0][:, 0] for f in frames])
    ally = np.concatenate([f[0][:, 1] for f in frames])
    fig, ax = plt.subplots(figsize=(8, 3))
    lo, hi = allx.min() - 0.3, allx.max() + 0.3
    ax.plot([lo, hi], [-np.tan(slope) * lo, -np.tan(slope) * hi], "k", lw=1)
    ax.set_xlim(lo, hi)
    ax.set_ylim(min(ally.min(), -np.tan(slope) * hi) - 0.1, ally.max() + 0.1)
    ax.set_aspect("equal")
    (line,) = ax.plot([], [], "-o", ms=3, lw=2)
    label = ax.text(0.01, 0.9, "", transform=ax.transAxes, fontsize=9)

    def draw(n):
        pts, i, t = frames[n]
        line.set_data(pts[:, 0], pts[:, 1])
        line.set_color(f"C{i % 10}")
        label.set_text(f"t = {t:.3f}  {model.domain_names[i]}")
        return line, label

    anim = FuncAnimation(fig, draw, frames=len(frames), blit=True)
    anim.save(path, writer=PillowWriter(fps=fps))
    plt.close(fig)


def timing_bars(ours: dict, human: dict, path):
    """Gait events in % of the cycle, the model beside human walking (Fig. 4)."""
    keys = list(human)
    fig, ax = plt.subplots(figsize=(7, 3))
    y = np.arange(len(keys))
    ax.barh(y + 0.2, [ours[k] for k in keys], 0.4, label="model")
    ax.barh(y - 0.2, [human[k] for k in keys], 0.4, label="human")
    ax.set_yticks(y, keys)
    ax.set_xlabel("% of the gait cycle")
    ax.set_xlim(0, 100)
    ax.legend(fontsize=8)
    ax.set_title("Fig. 4: gait timing")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def phase(model, segments, path, title="Fig. 5: phase portraits"):
    """Angle against rate for every coordinate (by name), all segments."""
    names = []
    for _, i, _, _ in segments:
        names += [n for n in model.table.coordinates[i] if n not in names]
    cols = min(3, len(names))
    rows = int(np.ceil(len(names) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3 * rows), squeeze=False)
    for k, name in enumerate(names):
        ax = axes.flat[k]
        for _, i, ts, xs in segments:
            c = model.table.coordinates[i]
            if name in c:
                j = c.index(name)
                ax.plot(xs[:, j], xs[:, len(c) + j], color=f"C{i % 10}", lw=1.2)
        ax.set_title(name, fontsize=9)
    for ax in list(axes.flat)[len(names):]:
        ax.axis("off")
    fig.suptitle(title + " (colour = domain)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def multipliers(model, samples, path):
    """Fig. 6: the domain timeline, the contact multipliers and the ankle inputs;
    ``samples``: ``[(domain index, ts, {"u", "lambda", "virtual_heel"?})]`` along a step."""
    fig, (axd, axl, axu) = plt.subplots(3, 1, figsize=(9, 7), sharex=True,
                                        gridspec_kw={"height_ratios": [1, 3, 3]})
    for i, ts, out in samples:
        name = model.domain_names[i]
        c = f"C{i % 10}"
        axd.axvspan(ts[0], ts[-1], color=c, alpha=0.5)
        axd.text((ts[0] + ts[-1]) / 2, 0.5, name, ha="center", va="center", fontsize=8)
        lam = np.asarray(out.get("lambda", np.zeros((len(ts), 0))))
        if lam.shape[-1] == 1:
            axl.plot(ts, lam[:, 0], color=c, label=f"{name}: heel")
        elif lam.shape[-1] == 2:
            axl.plot(ts, lam[:, 1], color=c, label=f"{name}: toe (vertical)")
        if "virtual_heel" in out:
            axl.plot(ts, out["virtual_heel"], color=c, ls="--", label=f"{name}: heel (virtual)")
        u = np.asarray(out["u"])
        axu.plot(ts, u[:, 0], color=c, label=f"{name}: stance ankle" if i == 0 else None)
        axu.plot(ts, u[:, -1], color=c, ls=":", label=f"{name}: swing ankle" if i == 0 else None)
        for a in (axl, axu):
            a.axvline(ts[-1], color="0.6", ls=":", lw=0.8)
    axd.set_yticks([])
    axl.set_ylabel("multiplier [N]")
    axl.legend(fontsize=7)
    axu.set_ylabel("ankle input [N m]")
    axu.set_xlabel("time [s]")
    axu.legend(fontsize=7, title="solid: stance ankle, dotted: swing ankle", title_fontsize=7)
    axd.set_title("Fig. 6: domains, multipliers, ankle inputs")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def ground(model, samples, path, title="ground reactions along one step"):
    """The stance foot's ground reaction along a step: normal forces (the whole foot,
    its pinned point, the held swing toe), friction ratios against the friction
    coefficient, and the centre of pressure against the sole (m ahead of the heel)
    where the sole is flat; each domain's least value is written beside it.
    ``samples``: :func:`jaxwalk.simulate.trajectory` of the step (outputs
    ``stance_normal``, ``stance_friction``, ``stance_cop``, ``foot_flat``,
    ``sole_length``, ``friction_limit``, and where a domain has them ``point_normal``,
    ``swing_toe_normal``, ``swing_toe_friction``)."""
    first = samples[0][3]
    foot, mu = float(np.ravel(first["sole_length"])[0]), float(np.ravel(first["friction_limit"])[0])
    fig, (axd, axn, axf, axc) = plt.subplots(4, 1, figsize=(9, 9), sharex=True,
                                             gridspec_kw={"height_ratios": [1, 3, 2, 3]})
    said = set()

    def once(label):  # a legend entry the first time only
        if label in said:
            return None
        said.add(label)
        return label

    for i, ts, _, out in samples:
        name, c = model.domain_names[i], f"C{i % 10}"
        ts = np.asarray(ts)
        o = {k: np.asarray(v) for k, v in out.items()}
        mid = (ts[0] + ts[-1]) / 2
        axd.axvspan(ts[0], ts[-1], color=c, alpha=0.5)
        axd.text(mid, 0.5, name, ha="center", va="center", fontsize=8)
        axn.plot(ts, o["stance_normal"], color=c, lw=2, label=once("stance foot"))
        if "point_normal" in o and not np.allclose(o["point_normal"], o["stance_normal"]):
            axn.plot(ts, o["point_normal"], color=c, ls="--", label=once("pinned point"))
        axf.plot(ts, o["stance_friction"], color=c, lw=2)
        if "swing_toe_normal" in o:
            toe = o["swing_toe_normal"]
            axn.plot(ts, toe, color=c, ls=":", label=once("held swing toe"))
            # a toe that carries next to nothing (tl ends at zero by design) has no meaningful ratio
            axf.plot(ts, np.where(toe > 0.05, o["swing_toe_friction"], np.nan), color=c, ls=":")
        if o["foot_flat"][0] > 0.5:
            cop = o["stance_cop"]
            axc.plot(ts, cop, color=c, lw=2)
            margin = float(np.min(np.minimum(cop, foot - cop)))
            axc.text(mid, foot * 1.05, f"{margin:+.3f}", ha="center", va="bottom", fontsize=7,
                     color="C3" if margin < 0 else "0.2")
        axn.text(mid, 0, f"{float(np.min(o['stance_normal'])):.2f}", ha="center", va="top", fontsize=7)
        for a in (axn, axf, axc):
            a.axvline(ts[-1], color="0.6", ls=":", lw=0.8)
    axd.set_yticks([])
    axd.set_title(title)
    axn.axhline(0.0, color="k", lw=0.8)
    axn.set_ylabel("normal force [N]")
    axn.legend(fontsize=7, title="numbers: least stance normal force [N]", title_fontsize=7)
    axf.axhline(mu, color="C3", lw=1, ls="--", label=f"mu = {mu:g}")
    axf.set_ylabel("|f_x| / f_y")
    axf.legend(fontsize=7, title="solid: stance foot, dotted: held toe", title_fontsize=7)
    axc.axhspan(0.0, foot, color="0.85", label="the sole (heel 0 to toe)")
    axc.set_ylabel("centre of pressure\n[m ahead of the heel]")
    axc.set_xlabel("time [s]")
    axc.legend(fontsize=7, loc="lower right", title="flat sole only; numbers: least margin [m]", title_fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# Outcome colours of basin maps, by name (jaxwalk.batch.OUTCOMES).
OUTCOME_COLOURS = {
    "converged": "#2ca02c", "not_converged": "#bcbd22", "fall": "#d62728", "scuff": "#ff7f0e",
    "contact_pull": "#9467bd", "slip": "#8c564b", "tip": "#e377c2", "hyperextension": "#17becf",
    "guard_order": "#1f77b4", "time_limit": "#7f7f7f", "solver_failed": "#000000", "nonfinite": "#444444",
    # contacts = "unilateral"
    "undeclared": "#f7b6d2", "inconsistent": "#c5b0d5", "ambiguous": "#dbdb8d", "zeno": "#9edae5",
}


def _cells(xs, ys):
    """``imshow`` extent that centres cell ``(i, j)`` on the grid point ``(xs[i], ys[j])``
    (grid ``xs (nx,)``, ``ys (ny,)``, evenly spaced; ``None`` for a single row or column)."""
    if len(xs) < 2 or len(ys) < 2:
        return None
    hx, hy = (xs[-1] - xs[0]) / (len(xs) - 1) / 2, (ys[-1] - ys[0]) / (len(ys) - 1) / 2
    return [xs[0] - hx, xs[-1] + hx, ys[0] - hy, ys[-1] + hy]


def basin_slice(xs, ys, outcome, survived, outcome_names, labels, star, steps, path, title=""):
    """A 2-D basin slice: outcome of each grid state (left; ``outcome (nx, ny)``
    codes into ``outcome_names``) and steps survived (right), fixed point starred."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    colours = [OUTCOME_COLOURS.get(n, "#aaaaaa") for n in outcome_names]
    ext = _cells(xs, ys)
    fig, (ax, axs) = plt.subplots(1, 2, figsize=(11, 4.6))
    ax.imshow(np.asarray(outcome).T, origin="lower", extent=ext, aspect="auto", interpolation="nearest",
              cmap=ListedColormap(colours), vmin=-0.5, vmax=len(colours) - 0.5)
    present = sorted(set(np.asarray(outcome).ravel().tolist()))
    ax.legend(handles=[Patch(color=colours[c], label=outcome_names[c]) for c in present],
              fontsize=8, loc="upper right")
    im = axs.imshow(np.asarray(survived).T, origin="lower", extent=ext, aspect="auto",
                    interpolation="nearest", cmap="viridis", vmin=0, vmax=steps)
    fig.colorbar(im, ax=axs, label="steps survived")
    for a in (ax, axs):
        a.plot(*star, "*", ms=14, mfc="white", mec="k")
        a.set_xlabel(labels[0])
        a.set_ylabel(labels[1])
    ax.set_title("outcome (star: fixed point)", fontsize=9)
    axs.set_title(f"steps survived (of {steps})", fontsize=9)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def survival_overlay(curves: dict, path, title=""):
    """Several survival curves on one axis, each with its Wilson 95 % band:
    ``{label: (radii (k,), fraction (k,), ci (k, 2))}`` (the same samples for each,
    so the curves compare gaits, not draws)."""
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for c, (label, (radii, frac, ci)) in enumerate(curves.items()):
        ci = np.asarray(ci)
        ax.fill_between(radii, ci[:, 0], ci[:, 1], color=f"C{c}", alpha=0.25)
        ax.plot(radii, frac, "o-", color=f"C{c}", label=label)
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("perturbation radius r [-] (z = z* + r scale u; scale in rad, rad/s)")
    ax.set_ylabel("fraction converged [-] (band: Wilson 95 %)")
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def survival_curve(radii, counts, ci, outcome_names, path, title=""):
    """Fraction converged against perturbation radius with its Wilson 95 % band
    (left) and the share of every outcome (right); ``counts (radii, outcomes)``,
    ``ci (radii, 2)`` the band."""
    counts, ci = np.asarray(counts), np.asarray(ci)
    n = counts.sum(axis=1)
    frac = counts[:, 0] / n
    fig, (ax, axs) = plt.subplots(1, 2, figsize=(11, 4.2))
    ax.fill_between(radii, ci[:, 0], ci[:, 1], color="C2", alpha=0.3, label="Wilson 95 % CI")
    ax.plot(radii, frac, "o-", color="C2", label="converged")
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("perturbation radius r [-] (z = z* + r scale u; scale in rad, rad/s)")
    ax.set_ylabel("fraction converged [-]")
    ax.legend(fontsize=8)
    bottom = np.zeros(len(radii))
    for c, name in enumerate(outcome_names):
        if counts[:, c].any():
            share = counts[:, c] / n
            axs.fill_between(radii, bottom, bottom + share, color=OUTCOME_COLOURS.get(name, "#aaaaaa"),
                             label=name, alpha=0.85, step=None)
            bottom = bottom + share
    axs.set_ylim(0, 1)
    axs.set_xlabel("perturbation radius r [-] (z = z* + r scale u; scale in rad, rad/s)")
    axs.set_ylabel("share of outcomes [-]")
    axs.legend(fontsize=8, loc="lower left")
    for a in (ax, axs):
        if len(radii) > 1 and radii.min() > 0 and radii.max() / radii.min() > 20:
            a.set_xscale("log")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


OUTCOME_COLOURS.update({"singular": "#aec7e8", "diverged": "#c49c94", "sequence_changed": "#ffbb78"})


def _no_gait_legend(ax, codes, colours, outcome_names, loc):
    """A legend of the failures ``codes`` (into ``outcome_names``) of points without a gait."""
    from matplotlib.patches import Patch

    present = sorted(set(int(c) for c in np.asarray(codes).ravel()))
    if present:
        ax.legend(handles=[Patch(color=colours[c], label=f"no gait: {outcome_names[c]}") for c in present],
                  fontsize=7, loc=loc)


def search_points(pts, rho, status, outcome_names, labels, path, title=""):
    """A sampled search, every pair of its fields (more than 4: consecutive pairs,
    each field once): each point (``pts (P, D)``) by its most stable gait's spectral
    radius (``rho (P,)``, inf where none) or, where no gait exists, by its failure
    (``status (P,)``, codes into ``outcome_names``)."""
    d = pts.shape[1]  # >= 2
    if d <= 4:
        pairs = [(i, j) for i in range(d) for j in range(i + 1, d)]
    else:
        pairs = [(i, i + 1) for i in range(0, d - 1, 2)] + ([(d - 2, d - 1)] if d % 2 else [])
    cols = min(3, len(pairs))
    rows = -(-len(pairs) // cols)
    fig, axs = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.9 * rows), squeeze=False)
    colours = [OUTCOME_COLOURS.get(n, "#aaaaaa") for n in outcome_names]
    gait = np.isfinite(rho)
    for a, (i, j) in zip(axs.ravel(), pairs):
        a.scatter(pts[~gait, i], pts[~gait, j], c=[colours[int(c)] for c in status[~gait]], s=22, marker="x")
        if gait.any():
            im = a.scatter(pts[gait, i], pts[gait, j], c=rho[gait], cmap="viridis", vmin=0.0, vmax=2.0, s=26)
            fig.colorbar(im, ax=a, label="spectral radius", extend="max")
        a.set_xlabel(labels[i])
        a.set_ylabel(labels[j])
    for a in axs.ravel()[len(pairs):]:
        a.axis("off")
    _no_gait_legend(axs.ravel()[0], status[~gait], colours, outcome_names, loc="best")
    fig.suptitle(title + " (dots: a gait, by spectral radius; crosses: none, by the failure)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _search_panel(ax, xs, ys, rho, status, outcome_names, labels, fig):
    """One 2-D search map on ``ax``: spectral radius of each point's most stable gait
    (colour), the rho = 1 contour (black), the existence boundary (white dashes),
    and, where no gait exists, the points' failure (hatched categories)."""
    from matplotlib.colors import ListedColormap

    rho = np.where(np.isfinite(rho), rho, np.nan)
    ext = _cells(xs, ys)
    colours = [OUTCOME_COLOURS.get(n, "#aaaaaa") for n in outcome_names]
    fail = np.where(np.isnan(rho), status, np.nan).T
    ax.imshow(fail, origin="lower", extent=ext, aspect="auto", interpolation="nearest",
              cmap=ListedColormap(colours), vmin=-0.5, vmax=len(colours) - 0.5, alpha=0.55)
    im = ax.imshow(rho.T, origin="lower", extent=ext, aspect="auto", interpolation="nearest", cmap="viridis",
                   vmin=0.0, vmax=2.0)  # one scale for every map: rho above 2 saturates
    fig.colorbar(im, ax=ax, label="spectral radius of the most stable gait", extend="max")
    if len(xs) > 1 and len(ys) > 1:
        X, Y = np.meshgrid(xs, ys, indexing="ij")
        if np.nanmin(rho, initial=np.inf) < 1 < np.nanmax(rho, initial=-np.inf):
            ax.contour(X, Y, np.nan_to_num(rho, nan=2.0), levels=[1.0], colors="k", linewidths=1.5)
        exists = np.isfinite(rho).astype(float)
        if 0 < exists.mean() < 1:
            ax.contour(X, Y, exists, levels=[0.5], colors="w", linestyles="--", linewidths=1.2)
    _no_gait_legend(ax, np.asarray(status)[np.isnan(rho)], colours, outcome_names, loc="upper right")
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])


def search_map(xs, ys, rho, status, outcome_names, labels, path, title=""):
    """Spectral radius over a 2-D grid (``rho (nx, ny)``, inf where no gait), its
    rho = 1 contour, the existence boundary and the failures where no gait exists."""
    fig, ax = plt.subplots(figsize=(7, 5))
    _search_panel(ax, xs, ys, rho, status, outcome_names, labels, fig)
    ax.set_title("black: rho = 1; white dashes: where gaits exist", fontsize=9)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


UNITS = {"period": "s", "speed": "m/s", "step_length": "m"}


def search_quantities(xs, ys, maps: dict, labels, path, title=""):
    """One panel per quantity ``{name: (nx, ny)}`` of each point's most stable gait."""
    n = max(1, len(maps))
    cols = min(3, n)
    rows = -(-n // cols)
    fig, axs = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.8 * rows), squeeze=False)
    ext = _cells(xs, ys)
    for a, (name, v) in zip(axs.ravel(), maps.items()):
        im = a.imshow(np.asarray(v, float).T, origin="lower", extent=ext, aspect="auto", interpolation="nearest")
        fig.colorbar(im, ax=a, label=f"{name} [{UNITS[name]}]" if name in UNITS else name)
        a.set_xlabel(labels[0])
        a.set_ylabel(labels[1])
        a.set_title(name, fontsize=9)
    for a in axs.ravel()[len(maps):]:
        a.axis("off")
    fig.suptitle(title + " (most stable gait per point; blank: none)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def search_slices(xs, ys, zs, rho, status, outcome_names, labels, path, title=""):
    """Search maps of a 3-D grid at some values ``zs`` of its third field."""
    n = len(zs)
    cols = min(3, n)
    rows = -(-n // cols)
    fig, axs = plt.subplots(rows, cols, figsize=(5.6 * cols, 4.2 * rows), squeeze=False)
    for k, a in enumerate(axs.ravel()[:n]):
        _search_panel(a, xs, ys, rho[:, :, k], status[:, :, k], outcome_names, labels[:2], fig)
        a.set_title(f"{labels[2]} = {zs[k]:.4g}", fontsize=9)
    for a in axs.ravel()[n:]:
        a.axis("off")
    fig.suptitle(title + " (black: rho = 1; white dashes: where gaits exist)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def search_branches(x, rho, states, family, label, coordinates, path, title=""):
    """1-D search: spectral radius and the first section coordinate of every gait
    against the parameter, one colour per family."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2))
    for f in sorted(set(np.asarray(family).tolist())):
        m = np.asarray(family) == f
        o = np.argsort(x[m])
        a.plot(x[m][o], rho[m][o], "o-", ms=3, label=f"family {f}")
        b.plot(x[m][o], states[m][o, 0], "o-", ms=3, label=f"family {f}")
    a.axhline(1.0, color="k", lw=0.8, ls="--")
    a.set_ylabel("spectral radius")
    b.set_ylabel(f"{coordinates[0]} at the section")
    for ax in (a, b):
        ax.set_xlabel(label)
        if len(x):
            ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
