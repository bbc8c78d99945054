/* Sweep page: parallel coordinates. One vertical axis per varying parameter and per headline
   metric; each job is a line through its values (log axes for positive values spanning > 20×,
   evenly spaced categories for text). Drag along an axis to keep only the jobs inside that range
   (brushing; the table's rows dim with their lines), double-click an axis to clear its brush. The
   best job by the metric chosen above (among the contenders: success rate first) is drawn bold and starred in the table. */
(function () {
  "use strict";
  const box = document.getElementById("sweep-parallel");
  if (!box) return;
  const pick = document.getElementById("sweep-metric");
  const better = JSON.parse(box.dataset.better || "{}"), labels = JSON.parse(box.dataset.labels || "{}"),
    scales = JSON.parse(box.dataset.scales || "{}");
  const NS = "http://www.w3.org/2000/svg";
  const el = (name, attrs, parent) => {
    const e = document.createElementNS(NS, name);
    Object.entries(attrs || {}).forEach(([k, v]) => e.setAttribute(k, v));
    if (parent) parent.appendChild(e);
    return e;
  };
  let data = null, axes = [], brushes = {};

  function scaleOf(values) {
    const nums = values.filter(v => typeof v === "number" && isFinite(v));
    if (nums.length && nums.length === values.filter(v => v !== null && v !== undefined).length) {
      let lo = Math.min(...nums), hi = Math.max(...nums);
      const log = lo > 0 && hi / lo > 20;
      const f = log ? Math.log10 : (x => x);
      let a = f(lo), b = f(hi);
      if (a === b) { a -= 0.5; b += 0.5; }
      return { kind: log ? "log" : "linear", lo, hi, pos: v => (typeof v === "number" && isFinite(v)) ? (f(v) - a) / (b - a) : null };
    }
    const cats = [...new Set(values.map(v => JSON.stringify(v)))];
    return { kind: "category", cats, pos: v => cats.length < 2 ? 0.5 : cats.indexOf(JSON.stringify(v)) / (cats.length - 1) };
  }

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

  function bestJob(metric) {
    const dir = better[metric] || "higher";
    let best = null;
    contenders(data, metric).forEach(j => {
      const v = j.metrics[metric];
      if (typeof v !== "number" || !isFinite(v) || dir === "none") return;
      if (best === null || (dir === "lower" ? v < best.metrics[metric] : v > best.metrics[metric])) best = j;
    });
    return best;
  }

  function active(j) {
    return axes.every((ax, i) => {
      const b = brushes[i];
      if (!b) return true;
      const p = ax.scale.pos(ax.get(j));
      return p !== null && p >= b[0] && p <= b[1];
    });
  }

  function draw() {
    const t0 = performance.now();
    box.innerHTML = "";
    const W = Math.max(box.clientWidth || 0, 640), H = 300, m = { l: 80, r: 80, t: 34, b: 24 };
    const svg = el("svg", { width: W, height: H, viewBox: `0 0 ${W} ${H}`, role: "img",
                            "aria-label": `parallel coordinates of ${data.jobs.length} jobs` }, box);
    const x = i => m.l + (axes.length < 2 ? 0.5 : i / (axes.length - 1)) * (W - m.l - m.r);
    const y = p => m.t + (1 - p) * (H - m.t - m.b);
    const metric = pick ? pick.value : null, best = metric ? bestJob(metric) : null;
    const lines = el("g", { class: "lines" }, svg);
    data.jobs.forEach(j => {
      let d = "", pen = false;
      axes.forEach((ax, i) => {
        const p = ax.scale.pos(ax.get(j));
        if (p === null) { pen = false; return; }
        d += `${pen ? "L" : "M"}${x(i).toFixed(1)},${y(p).toFixed(1)}`;
        pen = true;
      });
      const cls = "job" + (active(j) ? "" : " dim") + (best && j.run_id === best.run_id ? " best" : "");
      const path = el("path", { d, class: cls, "data-job": j.job }, lines);
      el("title", {}, path).textContent = `job ${j.job}` + (best && j === best ? " (best " + metric + ")" : "");
    });
    axes.forEach((ax, i) => {
      const g = el("g", { class: "axis", transform: `translate(${x(i)},0)`, tabindex: 0, role: "group",
                          "aria-label": `axis ${ax.name}: arrow keys filter, Escape clears` }, svg);
      el("line", { x1: 0, x2: 0, y1: y(0), y2: y(1) }, g);
      const label = el("text", { y: m.t - 18, "text-anchor": "middle", class: ax.metric ? "metric" : "param" }, g);
      const text = labels[ax.name] || ax.name;
      label.textContent = text.length > 24 ? "…" + text.slice(-23) : text;
      el("title", {}, label).textContent = ax.name;
      const ends = ax.scale.kind === "category" ? [ax.scale.cats[0], ax.scale.cats[ax.scale.cats.length - 1]]
        : [ax.scale.lo, ax.scale.hi].map(v => Number(v * (scales[ax.name] || 1)).toPrecision(3));
      el("text", { y: y(0) + 14, "text-anchor": "middle", class: "tick" }, g).textContent = String(ends[0]);
      el("text", { y: y(1) - 4, "text-anchor": "middle", class: "tick" }, g).textContent = String(ends[1]);
      if (brushes[i]) el("rect", { x: -7, width: 14, y: y(brushes[i][1]), height: y(brushes[i][0]) - y(brushes[i][1]), class: "brush" }, g);
      const hit = el("rect", { x: -12, width: 24, y: y(1), height: y(0) - y(1), class: "hit" }, g);
      hit.addEventListener("mousedown", ev => {
        const top = svg.getBoundingClientRect().top;
        const p0 = 1 - (ev.clientY - top - m.t) / (H - m.t - m.b);
        const up = e2 => {
          window.removeEventListener("mouseup", up);
          const p1 = 1 - (e2.clientY - top - m.t) / (H - m.t - m.b);
          brush(i, Math.min(p0, p1), Math.max(p0, p1));
        };
        window.addEventListener("mouseup", up);
      });
      hit.addEventListener("dblclick", () => brush(i, null, null));
      // keyboard: on a focused axis, an arrow key puts a brush of a quarter of it in the middle,
      // the next ones move it (shift: finer), Escape clears it
      g.addEventListener("keydown", ev => {
        const b = brushes[i], step = ev.shiftKey ? 0.02 : 0.125;
        if ((ev.key === "ArrowUp" || ev.key === "ArrowDown") && !b) brush(i, 0.375, 0.625);
        else if (ev.key === "ArrowUp" || ev.key === "ArrowDown") {
          const d = ev.key === "ArrowUp" ? step : -step, lo = Math.min(Math.max(b[0] + d, 0), 1 - (b[1] - b[0]));
          brush(i, lo, lo + (b[1] - b[0]));
        } else if (ev.key === "Escape") brush(i, null, null);
        else return;
        ev.preventDefault();
        const again = box.querySelectorAll("g.axis")[i];  // the plot was redrawn: keep the focus
        if (again) again.focus();
      });
    });
    document.querySelectorAll("#sweep-table tr[data-job]").forEach(tr => {
      const j = data.jobs.find(k => String(k.job) === tr.dataset.job);
      tr.classList.toggle("dim", !!j && !active(j));
      tr.classList.toggle("best", !!(j && best && j.run_id === best.run_id));
    });
    box.dataset.ms = String(performance.now() - t0);
    box.dataset.state = "ready";
  }

  function brush(i, lo, hi) {
    if (lo === null || hi - lo < 0.01) delete brushes[i]; else brushes[i] = [Math.max(0, lo), Math.min(1, hi)];
    draw();
  }

  fetch(box.dataset.url).then(r => { if (!r.ok) throw new Error("sweep: HTTP " + r.status); return r.json(); })
    .then(d => {
      data = d;
      const metrics = JSON.parse(box.dataset.metrics || "[]").filter(k => d.metrics.includes(k));
      axes = d.params.map(p => ({ name: p, get: j => j.params[p] }))
        .concat((metrics.length ? metrics : d.metrics.slice(0, 4)).map(k => ({ name: k, metric: true, get: j => j.metrics[k] })));
      axes.forEach(ax => { ax.scale = scaleOf(d.jobs.map(ax.get)); });
      // a metric every job shares (a fixed training time) says nothing here
      axes = axes.filter(ax => !ax.metric || new Set(d.jobs.map(j => JSON.stringify(ax.get(j)))).size > 1);
      window.SdfParallel = { brush, clear: () => { brushes = {}; draw(); } };
      draw();
      if (pick) pick.addEventListener("change", draw);
      const clear = document.getElementById("sweep-parallel-clear");
      if (clear) clear.addEventListener("click", () => window.SdfParallel.clear());
    })
    .catch(err => { box.textContent = String(err); box.dataset.state = "error"; });
})();
