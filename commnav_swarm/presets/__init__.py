"""TOML presets: the paper's figures and swarms for scale runs. Their names are listed here once."""

PAPER_PRESETS = ("fig3", "fig4", "fig7", "fig8")
"""Reproductions of the paper's figures (Figs. 3–9), at the wide-margin operating point: the robots start between
the base and the target and settle ~17 dB above γ_t."""
OPERATING_POINTS: dict[str, tuple[str, ...]] = {
    "wide": PAPER_PRESETS,
    "constrained": tuple(f"{p}-constrained" for p in PAPER_PRESETS),
}
"""The paper's figures at each operating point, in the order of :data:`PAPER_PRESETS`. "constrained": the same
world with the robots coming from the far side of the target; they settle ~6 dB above γ_t, where fading costs
packets and the communication constraint binds (each preset's comment says how the geometry was chosen)."""
RECEDING_PRESETS = ("fig4-receding", "fig8-receding")
"""The constrained operating point with a target that moves away from the base (centralized, decentralized)."""
SWARM_PRESETS = ("swarm64", "swarm128")
"""The paper's model with 64 and 128 small robots, for scale runs of the swarm as processes."""
PRESETS = tuple(p for point in OPERATING_POINTS.values() for p in point) + RECEDING_PRESETS + SWARM_PRESETS
DEFAULT_PRESET = "fig3"
"""The scenario of every command and function that takes one, when none is given (`sim`, `up`, `sweep`, …)."""
SCENARIO_HELP = f"Preset ({', '.join(PRESETS)}) or TOML path."
"""The help text of every ``--scenario`` option."""
