"""Studies: the paper's tables and rovlib's studies, flown and replayed, and what keeps them repeatable.

Tables 2–6 (``experiments``, §3.1–3.4) as campaigns of seeded closed-loop flights (``campaigns``)
of the comparison's columns (``comparison_columns``) run by an engine (``engine``) through the
result cache (``cache``), the operating envelope (``envelope``), the
out-of-sample study (``outofsample``), the feature detector comparison (``feature_comparison``,
§2.1–2.2), controller tuning in simulation (``tuning``), the loop's benchmark (``bench``), the
notebooks' first cell (``notebook``), the notebooks' watched runs (``notebook_runner``) and the
checks of the committed figures and results (``figures_check``, ``results_check``, and the
stamps the results' producers write for it, ``stamps``).

May import: anything of rovlib but cli.
"""
