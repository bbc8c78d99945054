/* Sweep page: the chosen final metric against each varying parameter. */
(function () {
  "use strict";
  const box = document.getElementById("sweep-plots"), pick = document.getElementById("sweep-metric");
  if (!box || !pick) return;
  let data = null;
  function draw() {
    box.innerHTML = "";
    const metric = pick.value;
    data.params.forEach(p => {
      const jobs = data.jobs.filter(j => typeof j.metrics[metric] === "number");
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
      SdfPlot.scatter(box, {
        title: `${metric} vs ${p}`, xLabel: p, categories: cats, lines: numeric,
        series: [{ name: metric, x: xs, y: jobs.map(j => j.metrics[metric]), labels: jobs.map(j => "job " + j.job) }],
      });
    });
    box.dataset.state = "ready";
  }
  fetch(box.dataset.url).then(r => { if (!r.ok) throw new Error("sweep: HTTP " + r.status); return r.json(); })
    .then(d => { data = d; draw(); pick.addEventListener("change", draw); })
    .catch(err => { box.textContent = String(err); });
})();
