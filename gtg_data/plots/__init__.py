"""PNG figures of store-wide statistics (matplotlib, Agg backend), kept out of gtg_data.store so that reading
and writing a store never imports a plotting library."""

from gtg_data.plots.histogram import class_share_text, plot_score_histogram

__all__ = ["class_share_text", "plot_score_histogram"]
