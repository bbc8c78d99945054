/* Small SVG charts for the results pages (no dependencies): SdfPlot.line and SdfPlot.scatter. */
(function (global) {
  "use strict";
  const SVG = "http://www.w3.org/2000/svg";
  const COLORS = ["#d9773a", "#2a6fc8", "#2f8f4e", "#9b4dca", "#c23b3b", "#13a3a3", "#b7791f",
                  "#5d6d7e", "#e05d9c", "#7a8b2a"];

  function el(name, attrs, parent) {
    const node = document.createElementNS(SVG, name);
    for (const k in attrs || {}) node.setAttribute(k, attrs[k]);
    if (parent) parent.appendChild(node);
    return node;
  }

  function finite(v) { return typeof v === "number" && isFinite(v); }

  /* "nice" tick values covering [lo, hi] (about n of them) */
  function ticks(lo, hi, n) {
    if (!(hi > lo)) { const d = Math.abs(lo) * 0.1 || 1; lo -= d; hi += d; }
    const raw = (hi - lo) / Math.max(1, n);
    const mag = Math.pow(10, Math.floor(Math.log10(raw)));
    const step = [1, 2, 2.5, 5, 10].map(m => m * mag).find(s => s >= raw) || 10 * mag;
    const out = [];
    for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) out.push(+v.toPrecision(12));
    return { lo: Math.min(lo, out[0]), hi: Math.max(hi, out[out.length - 1]), values: out };
  }

  function fmt(v) {
    if (!finite(v)) return "—";
    const a = Math.abs(v);
    if (a !== 0 && (a < 1e-3 || a >= 1e5)) return v.toExponential(2);
    return +v.toPrecision(4) + "";
  }

  function frame(container, opts) {
    const card = document.createElement("div");
    card.className = "chart";
    const h = document.createElement("h3");
    h.textContent = opts.title || "";
    card.appendChild(h);
    container.appendChild(card);
    return { card, h };
  }

  /* draw axes/grid for x in [x0,x1] (or categories), y in [y0,y1]; returns scale functions */
  function axes(svg, W, H, m, xt, yt, opts) {
    const sx = v => m.l + (v - xt.lo) / (xt.hi - xt.lo || 1) * (W - m.l - m.r);
    const tf = opts.logY ? (v => Math.log10(v)) : (v => v);
    const sy = v => H - m.b - (tf(v) - yt.lo) / (yt.hi - yt.lo || 1) * (H - m.t - m.b);
    const grid = el("g", { class: "grid" }, svg), ax = el("g", { class: "axis" }, svg);
    yt.values.forEach(v => {
      const y = H - m.b - (v - yt.lo) / (yt.hi - yt.lo || 1) * (H - m.t - m.b);
      el("line", { x1: m.l, x2: W - m.r, y1: y, y2: y }, grid);
      const t = el("text", { x: m.l - 5, y: y + 3, "text-anchor": "end" }, ax);
      t.textContent = opts.logY ? fmt(Math.pow(10, v)) : fmt(v);
    });
    (opts.categories ? opts.categories.map((c, i) => [i, c]) : xt.values.map(v => [v, fmt(opts.logX ? Math.pow(10, v) : v)])).forEach(([v, label]) => {
      const x = sx(v);
      el("line", { x1: x, x2: x, y1: m.t, y2: H - m.b }, grid);
      const t = el("text", { x: x, y: H - m.b + 13, "text-anchor": "middle" }, ax);
      t.textContent = String(label).length > 14 ? String(label).slice(0, 13) + "…" : label;
    });
    el("path", { d: `M${m.l},${m.t}V${H - m.b}H${W - m.r}`, fill: "none" }, ax);
    if (opts.xLabel) { const t = el("text", { x: (W + m.l) / 2, y: H - 3, "text-anchor": "middle" }, ax); t.textContent = opts.xLabel; }
    return { sx, sy };
  }

  function legend(card, series) {
    if (series.length < 2) return;
    const lg = document.createElement("div");
    lg.className = "legend";
    series.forEach((s, i) => {
      const span = document.createElement("span");
      const sw = document.createElement("i");
      sw.style.background = s.color || COLORS[i % COLORS.length];
      span.appendChild(sw);
      span.appendChild(document.createTextNode(s.name));
      lg.appendChild(span);
    });
    card.appendChild(lg);
  }

  /* a chart of one or more series: {title, xLabel, series: [{name, x: [...], y: [...]}], points, lines,
     categories (x are indices into it), logY (toggle shown when all y > 0)} */
  function chart(container, opts) {
    const { card, h } = frame(container, opts);
    const holder = document.createElement("div");
    card.appendChild(holder);
    const series = opts.series.map((s, i) => Object.assign({ color: COLORS[i % COLORS.length] }, s));
    const ys = [].concat(...series.map(s => s.y.filter(finite)));
    const xsAll = [].concat(...series.map(s => s.x.filter(finite)));
    const spread = v => v.length > 0 && v.every(x => x > 0) && Math.max(...v) / Math.min(...v);
    let logY = false, logX = !opts.categories && spread(xsAll) >= 100;
    function toggle(label, on, set) {
      const lab = document.createElement("label");
      const cb = document.createElement("input");
      cb.type = "checkbox";
      cb.checked = on;
      cb.addEventListener("change", () => { set(cb.checked); draw(); });
      lab.appendChild(cb);
      lab.appendChild(document.createTextNode(" " + label));
      h.appendChild(lab);
    }
    if (!opts.categories && spread(xsAll) > 5) toggle("log x", logX, v => { logX = v; });
    if (spread(ys) > 50) toggle("log y", false, v => { logY = v; });
    function draw() {
      holder.innerHTML = "";
      const W = 460, H = 230, m = { l: 52, r: 22, t: 10, b: opts.xLabel ? 32 : 22 };
      const svg = el("svg", { viewBox: `0 0 ${W} ${H}`, role: "img", "aria-label": opts.title || "chart" }, holder);
      const xs = [].concat(...series.map(s => s.x.filter(finite)));
      if (!xs.length || !ys.length) {
        const t = el("text", { x: W / 2, y: H / 2, "text-anchor": "middle", class: "readout" }, svg);
        t.textContent = "no data";
        return;
      }
      const tf = logY ? (v => Math.log10(v)) : (v => v);
      const tys = ys.map(tf), txs = logX ? xs.map(v => Math.log10(v)) : xs;
      const xt = opts.categories ? { lo: -0.5, hi: opts.categories.length - 0.5, values: [] }
                                 : ticks(Math.min(...txs), Math.max(...txs), 5);
      const yt = ticks(Math.min(...tys), Math.max(...tys), 4);
      const ax = axes(svg, W, H, m, xt, yt, { logY, logX, categories: opts.categories, xLabel: opts.xLabel });
      const sy = ax.sy, sx = logX ? (v => ax.sx(Math.log10(v))) : ax.sx;
      series.forEach(s => {
        if (opts.lines !== false) {
          let d = "", pen = false;
          s.x.forEach((x, i) => {
            const y = s.y[i];
            if (finite(x) && finite(y) && (!logY || y > 0) && (!logX || x > 0)) { d += (pen ? "L" : "M") + sx(x).toFixed(1) + "," + sy(y).toFixed(1); pen = true; }
            else pen = false;
          });
          el("path", { d, fill: "none", stroke: s.color, "stroke-width": 1.6, "stroke-linejoin": "round" }, svg);
        }
        if (opts.points || s.x.length <= 60) {
          s.x.forEach((x, i) => {
            const y = s.y[i];
            if (!finite(x) || !finite(y) || (logY && y <= 0) || (logX && x <= 0)) return;
            const c = el("circle", { cx: sx(x), cy: sy(y), r: opts.points ? 3.5 : 2, fill: s.color }, svg);
            const t = el("title", {}, c);
            t.textContent = (s.labels ? s.labels[i] + ": " : (series.length > 1 ? s.name + ": " : "")) +
                            (opts.categories ? opts.categories[x] : fmt(x)) + " → " + fmt(y);
          });
        }
      });
      // hover readout: nearest x of the first series
      const read = el("text", { x: W - m.r, y: m.t + 8, "text-anchor": "end", class: "readout" }, svg);
      svg.addEventListener("mousemove", ev => {
        const r = svg.getBoundingClientRect();
        const px = (ev.clientX - r.left) * W / r.width;
        let best = null;
        series.forEach(s => s.x.forEach((x, i) => {
          if (!finite(x) || !finite(s.y[i]) || (logX && x <= 0)) return;
          const d = Math.abs(sx(x) - px);
          if (!best || d < best.d) best = { d, x, y: s.y[i], name: s.name };
        }));
        read.textContent = best ? `${series.length > 1 ? best.name + " " : ""}${opts.categories ? opts.categories[best.x] : fmt(best.x)}: ${fmt(best.y)}` : "";
      });
      svg.addEventListener("mouseleave", () => { read.textContent = ""; });
    }
    draw();
    legend(card, series);
    return card;
  }

  global.SdfPlot = {
    line: (container, opts) => chart(container, Object.assign({ lines: true }, opts)),
    scatter: (container, opts) => chart(container, Object.assign({ points: true }, opts)),
    fmt, COLORS,
  };
})(window);
