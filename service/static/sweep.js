/* Sweep page: the chosen final metric against each varying parameter, the best job (by that
   metric's direction, data-better, among the contenders: success rate first) drawn again as a dark
   point and named in the legend. */
(function () {
  "use strict";
  const box = document.getElementById("sweep-plots"), pick = document.getElementById("sweep-metric");
  if (!box || !pick) return;
  const better = JSON.parse(box.dataset.better || "{}");
  let data = null;
  // the jobs that may be the best by a metric (service/queries.py contenders): survivors (completed,
  // not collapsed) with a number and, where the sweep repeats configurations over seeds, only those
  // of the configurations with the highest success rate for it: one that fails more often never
  // wins by its survivors
  function contenders(d, metric) {
    const ok = d.jobs.filter(j => j.survived !== false && typeof j.metrics[metric] === "number" && isFinite(j.metrics[metric]));
    const groups = d.seed_groups || [];
    if (!groups.length) return ok;
    const rate = gi => (groups[gi] && groups[gi].metrics[metric]) ? groups[gi].metrics[metric].success_rate : null;
    const rates = ok.map(j => (j.group === null || j.group === undefined) ? null : rate(j.group)).filter(r => r !== null);
    if (!rates.length) return [];
    const top = Math.max(...rates);
    return ok.filter(j => j.group !== null && j.group !== undefined && rate(j.group) === top);
  }
  function best(jobs, metric) {
    const dir = better[metric];
    if (dir !== "higher" && dir !== "lower") return null;
    return jobs.reduce((b, j) => (b === null || (dir === "lower" ? j.metrics[metric] < b.metrics[metric]
                                                                 : j.metrics[metric] > b.metrics[metric]) ? j : b), null);
  }
  function draw() {
    box.innerHTML = "";
    const metric = pick.value;
    const scored = data.jobs.filter(j => typeof j.metrics[metric] === "number" && isFinite(j.metrics[metric]));
    const cands = contenders(data, metric);
    const top = scored.length > 1 && cands.length ? best(cands, metric) : null;
    data.params.forEach(p => {
      const jobs = scored.slice();
      const numeric = jobs.every(j => typeof j.params[p] === "number");
      let cats = null, xs;
      if (numeric) {
        jobs.sort((a, b) => a.params[p] - b.params[p]);
        xs = jobs.map(j => j.params[p]);
      } else {
        cats = [...new Set(jobs.map(j => JSON.stringify(j.params[p])))];
        xs = jobs.map(j => cats.indexOf(JSON.stringify(j.params[p])));
        cats = cats.map(c => { const v = JSON.parse(c); return typeof v === "string" ? v : c; });
      }
      const series = [{ name: metric, x: xs, y: jobs.map(j => j.metrics[metric]), labels: jobs.map(j => "job " + j.job) }];
      const i = top ? jobs.indexOf(top) : -1;
      if (i >= 0) series.push({ name: `★ best: job ${top.job}`, x: [xs[i]], y: [jobs[i].metrics[metric]], color: "#1d232b", labels: [`best, job ${top.job}`] });
      const card = SdfPlot.scatter(box, { title: `${metric} vs ${p}`, xLabel: p, categories: cats, lines: false, series });
      if (i >= 0) card.dataset.best = String(top.job);
    });
    box.dataset.best = top ? String(top.job) : "";
    box.dataset.state = "ready";
  }
  fetch(box.dataset.url).then(r => { if (!r.ok) throw new Error("sweep: HTTP " + r.status); return r.json(); })
    .then(d => { data = d; draw(); pick.addEventListener("change", draw); })
    .catch(err => { box.textContent = String(err); box.dataset.state = "error"; });
})();
