/* Run page: metric curves from /api/runs/{id}/metrics. */
(function () {
  "use strict";
  const box = document.getElementById("metrics");
  if (!box) return;
  fetch(box.dataset.url).then(r => {
    if (!r.ok) throw new Error("metrics: HTTP " + r.status);
    return r.json();
  }).then(h => {
    box.innerHTML = "";
    if (!h.keys.length) { box.innerHTML = '<p class="muted">No metrics logged.</p>'; return; }
    h.keys.forEach(k => SdfPlot.line(box, {
      title: k + (h.returned_points < h.total_points ? ` (${h.returned_points} of ${h.total_points} points)` : ""),
      xLabel: "step", series: [{ name: k, x: h.steps, y: h.series[k] }],
    }));
    box.dataset.state = "ready";
  }).catch(err => {
    box.innerHTML = "";
    const p = document.createElement("p");
    p.className = "problem";
    p.textContent = String(err);
    box.appendChild(p);
  });
})();
