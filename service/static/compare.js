/* Compare page: the headline quality against training time, final values side by side and
   overlaid histories (from /api/compare). Run i keeps colour SdfPlot.COLORS[i] everywhere. */
(function () {
  "use strict";
  const get = url => fetch(url).then(r => { if (!r.ok) throw new Error("compare: HTTP " + r.status); return r.json(); });
  const fail = (box, err) => { box.textContent = String(err); box.dataset.state = "error"; console.error(err); };

  const time = document.getElementById("compare-time");
  if (time) {
    const axes = JSON.parse(time.dataset.axes || "{}");
    get(time.dataset.url).then(c => {
      c.metrics.forEach(mk => {
        const ax = axes[mk] || { title: mk, scale: 1 };
        const series = c.runs.map(r => {
          const s = r.series[mk] || { steps: [], values: [] };
          return { name: r.run_id, x: s.steps, y: s.values.map(v => (v === null ? null : v * ax.scale)) };
        });
        if (series.some(s => s.x.length)) SdfPlot.line(time, { title: `${ax.title} against training time`, xLabel: "training time (s)", series });
      });
      if (!time.children.length) time.innerHTML = '<p class="muted">No evaluation logged with its training time.</p>';
      time.dataset.state = "ready";
    }).catch(err => fail(time, err));
  }

  const table = document.getElementById("compare-table"), plots = document.getElementById("compare-plots");
  if (!table || !plots) return;
  get(table.dataset.url).then(c => {
    const t = document.createElement("table");
    t.className = "list";
    const head = t.insertRow();
    head.appendChild(Object.assign(document.createElement("th"), { textContent: "metric", scope: "col" }));
    c.runs.forEach((r, i) => {
      const th = Object.assign(document.createElement("th"), { className: "num", scope: "col" });
      const a = Object.assign(document.createElement("a"), { href: "/runs/" + encodeURIComponent(r.run_id), textContent: r.run_id });
      a.style.color = SdfPlot.COLORS[i % SdfPlot.COLORS.length];
      th.appendChild(a);
      head.appendChild(th);
    });
    c.metrics.forEach(mk => {
      const row = t.insertRow();
      row.appendChild(Object.assign(document.createElement("th"), { textContent: mk, scope: "row" }));
      c.runs.forEach(r => { const td = row.insertCell(); td.className = "num"; td.textContent = SdfPlot.fmt(r.final[mk]); });
    });
    table.appendChild(t);
    c.metrics.forEach(mk => {
      const series = c.runs.map(r => ({ name: r.run_id, x: (r.series[mk] || { steps: [] }).steps, y: (r.series[mk] || { values: [] }).values }));
      if (series.some(s => s.x.length)) SdfPlot.line(plots, { title: mk, xLabel: "step", series });
    });
    if (!plots.children.length) plots.innerHTML = '<p class="muted">No logged history for these metrics.</p>';
    plots.dataset.state = "ready";
  }).catch(err => fail(table, err));
})();
