/* Run page: one curve per metric, each from /api/runs/{id}/metrics/{key} (downsampled by the
   server, rows without the metric skipped — e.g. evaluations logged between training steps). */
(function () {
  "use strict";
  const box = document.getElementById("metrics");
  if (!box) return;
  const keys = JSON.parse(box.dataset.keys || "[]");
  if (!keys.length) { box.innerHTML = '<p class="muted">No metrics logged.</p>'; box.dataset.state = "ready"; return; }
  Promise.all(keys.map(k => fetch(box.dataset.base + encodeURIComponent(k) + "?max_points=400").then(r => {
    if (!r.ok) throw new Error(`metric ${k}: HTTP ${r.status}`);
    return r.json();
  }))).then(all => {
    box.innerHTML = "";
    all.forEach(s => SdfPlot.line(box, {
      title: s.key + (s.returned_points < s.total_points ? ` (${s.returned_points} of ${s.total_points} points)` : ""),
      xLabel: "step", series: [{ name: s.key, x: s.steps, y: s.values }],
    }));
    box.dataset.state = "ready";
  }).catch(err => {
    box.innerHTML = "";
    const p = document.createElement("p");
    p.className = "problem";
    p.textContent = String(err);
    box.appendChild(p);
    console.error(err);
  });
})();
