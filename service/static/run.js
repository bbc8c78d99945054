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
    // in groups (quality, losses, speed, other: sdfrecon/records/headline.py); a metric that never changes
    // (a diagonal, a threshold) is listed, not plotted
    const groups = JSON.parse(box.dataset.groups || "{}");
    const byKey = Object.fromEntries(all.map(s => [s.key, s]));
    const order = Object.keys(groups).length ? groups : { metrics: keys };
    const constants = [];
    Object.entries(order).forEach(([group, ks]) => {
      const series = ks.map(k => byKey[k]).filter(s => s && s.values.length);
      const varying = series.filter(s => {
        const v = s.values.filter(x => x !== null);
        if (v.length && v.every(x => x === v[0])) { constants.push(`${s.key} = ${v[0]}`); return false; }
        return true;
      });
      if (!varying.length) return;
      const h = document.createElement("h3");
      h.className = "metric-group";
      h.textContent = group;
      box.appendChild(h);
      const row = document.createElement("div");
      row.className = "charts";
      box.appendChild(row);
      varying.forEach(s => SdfPlot.line(row, {
        title: s.key + (s.returned_points < s.total_points ? ` (${s.returned_points} of ${s.total_points} points)` : ""),
        xLabel: "step", series: [{ name: s.key, x: s.steps, y: s.values }],
      }));
    });
    if (constants.length) {
      const p = document.createElement("p");
      p.className = "muted constants";
      p.textContent = "constant: " + constants.join(", ");
      box.appendChild(p);
    }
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
