/* Compare page: final values side by side and overlaid histories, from /api/compare. */
(function () {
  "use strict";
  const table = document.getElementById("compare-table"), plots = document.getElementById("compare-plots");
  if (!table || !plots) return;
  fetch(table.dataset.url).then(r => { if (!r.ok) throw new Error("compare: HTTP " + r.status); return r.json(); })
    .then(c => {
      const t = document.createElement("table");
      t.className = "list";
      const head = t.insertRow();
      head.appendChild(Object.assign(document.createElement("th"), { textContent: "metric" }));
      c.runs.forEach((r, i) => {
        const th = document.createElement("th");
        th.className = "num";
        const a = Object.assign(document.createElement("a"), { href: "/runs/" + encodeURIComponent(r.run_id), textContent: r.run_id });
        a.style.color = SdfPlot.COLORS[i % SdfPlot.COLORS.length];
        th.appendChild(a);
        head.appendChild(th);
      });
      c.metrics.forEach(mk => {
        const row = t.insertRow();
        row.appendChild(Object.assign(document.createElement("th"), { textContent: mk }));
        c.runs.forEach(r => { const td = row.insertCell(); td.className = "num"; td.textContent = SdfPlot.fmt(r.final[mk]); });
      });
      table.appendChild(t);
      c.metrics.forEach(mk => {
        const series = c.runs.map(r => ({ name: r.run_id, x: (r.series[mk] || { steps: [] }).steps, y: (r.series[mk] || { values: [] }).values }));
        if (series.some(s => s.x.length)) SdfPlot.line(plots, { title: mk, xLabel: "step", series });
      });
      if (!plots.children.length) plots.innerHTML = '<p class="muted">No logged history for these metrics.</p>';
      plots.dataset.state = "ready";
    })
    .catch(err => { table.textContent = String(err); });
})();
