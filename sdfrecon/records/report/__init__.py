"""Sweep report: what a multirun found, as a table, plots and a contact sheet.

    python -m sdfrecon.records.report runs/sweeps/beta/<timestamp>   # also written at the sweep's end

Reads the run records of a sweep directory (``<sweep dir>/<job>/run.json``, ``metrics.jsonl``,
``eval/*.png``, ``turntable_geometry.gif``) and writes into the same directory:

* ``report.md`` -- the table of the swept parameters against the final metrics (PSNR, SSIM,
  Chamfer-L1 and the surface's signed bias as % of the ground truth's diagonal, F-score at 1%,
  training and wall time; the best job of each dataset by its task's first headline metric of
  :mod:`sdfrecon.records.headline` starred), the 20-views-against-all pairs (``dataset.n_views``) side by
  side with their change, failed jobs with their error, the best job per dataset, the figures;
  where the sweep repeats configurations over seeds, each configuration once ("Over seeds") as
  mean ± std over its completed jobs with its success rate ("2 of 4 completed": failed and
  collapsed jobs count), ranked by the rule of :mod:`sdfrecon.records.replicates`: success rate first;
* ``report.csv`` and ``report.json`` -- the same table for other tools;
* ``metrics.png`` -- PSNR and Chamfer of every job side by side;
* ``vs_beta.png`` / ``vs_s.png`` -- PSNR, Chamfer and surface bias against VolSDF's beta / NeuS's
  s (log axis; a run that learns the parameter is drawn at its final learnt value, as a star);
* ``psnr_vs_time.png`` -- held-out PSNR against training time for each job;
* ``views.png`` -- the jobs that differ in the number of training views, side by side;
* ``parallel.png`` -- parallel coordinates: each job a line through its swept parameters and
  headline metrics, coloured by the ranking metric, the best jobs bold;
* ``vs_params.png`` -- the ranking metric (and Chamfer-L1) against each other swept parameter;
* ``contact_sheet.png`` -- per job: its first evaluation render (ground truth | prediction |
  depth | normals) and a thumbnail of its mesh.

The swept parameters are found, not declared: the resolved configs' values that differ between
jobs, with a group's other keys hidden when they only follow its ``name`` (``dataset=lego``
changes ``dataset.root`` too). Nothing here imports torch.

Modules: :mod:`.load` (the jobs as the report sees them, and which parameters were swept),
:mod:`.tables` (the table, the seed groups, the pairs, the findings), :mod:`.plots` (the figures and
the contact sheet), :mod:`.write` (:func:`~sdfrecon.records.report.write.write_report`: all of it
into the sweep directory) and :mod:`.cli` (``python -m sdfrecon.records.report``).
"""
