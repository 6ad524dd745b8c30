"""The monitor's timeline as a figure: the toes' estimates with their 2-sigma bands (and the
recorded toes where the recording has them), the load, the class probabilities and the alarm."""

from __future__ import annotations


def timeline_figure(recording, result: dict, classes: list[str]):
    from ..plotting import plt
    t = result["t"]
    fig, axes = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    ax = axes[0]
    for name, colour in (("toe_a", "C0"), ("toe_b", "C1")):
        mean, sd = 1e3 * result[name], 1e3 * result[f"{name}_sd"]
        ax.plot(t, mean, color=colour, lw=1.2, label=f"{name} estimate")
        ax.fill_between(t, mean - 2 * sd, mean + 2 * sd, color=colour, alpha=0.25, lw=0, label=f"{name} 2 sigma")
        if name in recording:
            ax.plot(recording.t, 1e3 * recording[name], "k:", lw=1.0, label=f"{name} recorded")
    ax.set_ylabel("toe [mm]")
    ax.legend(fontsize=7, ncol=2)
    axes[1].plot(t, result["load"], color="C2", lw=1.0)
    axes[1].fill_between(t, result["load"] - 2 * result["load_sd"], result["load"] + 2 * result["load_sd"],
                         color="C2", alpha=0.25, lw=0)
    axes[1].set_ylabel("load on the drive [N]")
    for k, c in enumerate(classes):
        axes[2].plot(t, result[f"p_{c}"], lw=1.2, color=f"C{k}", label=c)
    axes[2].set_ylabel("probability")
    axes[2].set_ylim(-0.02, 1.02)
    axes[2].legend(fontsize=7, ncol=4)
    axes[2].set_xlabel("t [s]")
    if result["alarm_at_s"] is not None:
        for ax in axes:
            ax.axvline(result["alarm_at_s"], color="red", lw=1.0, ls="--")
        axes[2].set_title(f"alarm at {result['alarm_at_s']:.3f} s: {result['alarm_fault']}", fontsize=9, color="red")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def plot_timeline(recording, result: dict, classes: list[str], path) -> None:
    from ..plotting import plt, save_figure
    fig = timeline_figure(recording, result, classes)
    save_figure(fig, path)
    plt.close(fig)

