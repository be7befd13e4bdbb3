"""TOML presets reproducing the paper's figures (fig3, fig4, fig7, fig8)."""
