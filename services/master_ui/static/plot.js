// Stacked plots on uPlot (vendor/, MIT): one chart per panel, x zoom by dragging or the
// wheel, pan by shift+wheel (all panels of a stack follow; double-click resets), cursor
// read-outs in the legend, log y, and target marks with their alarm/abort bands. Live data
// updates a chart in place (setData) and keeps the operator's zoom.
"use strict";
const MVPlot = (() => {
  const COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b"];
  const stacks = new WeakMap();  // element -> {key, charts, panels, zoomed}

  function fmt(v, step) {
    const a = Math.abs(v);
    if (a === 0) return "0";
    if (a >= 1e5 || a < 1e-4) return v.toExponential(1);
    if (step) return v.toFixed(Math.max(0, Math.min(6, -Math.floor(Math.log10(step) + 1e-9))));
    return +v.toPrecision(3) + "";
  }

  // target marks: a diamond at the target, the alarm band (thick) and abort band (thin)
  function drawMarks(u, marks, logy) {
    if (!marks || !marks.length) return;
    const ctx = u.ctx, dpr = devicePixelRatio || 1;
    const Y = v => u.valToPos(logy ? Math.max(v, 1e-300) : v, "y", true);
    ctx.save();
    ctx.beginPath(); ctx.rect(u.bbox.left, u.bbox.top, u.bbox.width, u.bbox.height); ctx.clip();
    for (const mk of marks) {
      const xx = u.valToPos(mk.x, "x", true);
      for (const [band, color, w] of [[mk.abort, "#cf222e", 1], [mk.alarm, "#bf8700", 4]]) {
        if (!band) continue;
        ctx.strokeStyle = color; ctx.lineWidth = w * dpr; ctx.beginPath();
        ctx.moveTo(xx, Y(band[0])); ctx.lineTo(xx, Y(band[1])); ctx.stroke();
      }
      const yy = Y(mk.y), r = 5 * dpr;
      ctx.fillStyle = "#d0006f"; ctx.beginPath();
      ctx.moveTo(xx, yy - r); ctx.lineTo(xx + r, yy); ctx.lineTo(xx, yy + r); ctx.lineTo(xx - r, yy);
      ctx.closePath(); ctx.fill();
    }
    ctx.restore();
  }

  function yRange(p) {
    if (p.yrange) return () => p.yrange;
    return (u, lo, hi) => {
      const marks = p.marks || [];
      for (const mk of marks) {
        const top = mk.abort ? mk.abort[1] : mk.y;
        if (top > hi || hi === null) hi = top;
        if (!p.logy && (mk.y < lo || lo === null)) lo = mk.y;
      }
      if (lo === null || hi === null) return p.logy ? [1e-3, 1] : [-1, 1];
      if (p.logy) {
        lo = Math.max(lo, hi * 1e-9, 1e-300);
        return [Math.pow(10, Math.floor(Math.log10(lo))), Math.pow(10, Math.ceil(Math.log10(hi)))];
      }
      if (hi === lo) { const d = Math.abs(hi) || 1; return [lo - d, hi + d]; }
      const pad = 0.06 * (hi - lo);
      return [lo - pad, hi + pad];
    };
  }

  function chart(el, st, p, i, n, xlabel, width, height) {
    const colors = p.colors || COLORS;
    const last = i === n - 1;
    const series = [{label: xlabel || "x", value: (u, v) => v === null || v === undefined ? "-" : fmt(v)}];
    p.ys.forEach((_, k) => series.push({
      label: (p.names && p.names[k]) || p.label || `y${k + 1}`, stroke: colors[k % colors.length], width: 1.2,
      points: {show: p.markers || p.x.length < 12, size: 4}, spanGaps: false,
      value: (u, v) => v === null || v === undefined ? "-" : (+v).toPrecision(4)}));
    const opts = {
      width, height, series, legend: {show: true, live: true},
      cursor: {drag: {x: true, y: false}, sync: {key: st.syncKey}},
      scales: {x: {time: false, distr: p.logx ? 3 : 1, ...(p.xrange ? {range: () => p.xrange} : {})},
        y: {distr: p.logy ? 3 : 1, range: yRange(p)}},
      axes: [{show: last, label: last ? xlabel : undefined, size: last ? 40 : 0, labelSize: 16,
        font: "10px sans-serif", labelFont: "11px sans-serif", grid: {stroke: "#e5e5e5"}},
      {label: p.label, labelSize: 14, size: 58, font: "10px sans-serif", labelFont: "bold 10px sans-serif",
        grid: {stroke: "#e5e5e5"}, values: (u, vals) => vals.map(v => fmt(v))}],
      hooks: {
        draw: [u => drawMarks(u, st.panels[i].marks, st.panels[i].logy)],
        setSelect: [u => {  // a drag zooms every panel of the stack to the same x range
          if (u.select.width < 3) return;
          const min = u.posToVal(u.select.left, "x"), max = u.posToVal(u.select.left + u.select.width, "x");
          st.zoomed = true;
          for (const c of st.charts) { c.setScale("x", {min, max}); c.setSelect({width: 0, height: 0}, false); }
        }],
      },
    };
    const u = new uPlot(opts, [p.x, ...p.ys], el);
    u.over.addEventListener("wheel", ev => wheel(u, st, ev), {passive: false});
    return u;
  }

  // wheel: zoom x about the cursor; shift+wheel: pan x; every panel of the stack follows
  function wheel(u, st, ev) {
    ev.preventDefault();
    const {min, max} = u.scales.x;
    if (min === null || max === null) return;
    const span = max - min, at = u.posToVal(ev.offsetX, "x");
    let lo, hi;
    if (ev.shiftKey) {
      const d = Math.sign(ev.deltaY || ev.deltaX) * 0.1 * span;
      lo = min + d; hi = max + d;
    } else {
      const k = ev.deltaY < 0 ? 0.8 : 1.25;
      lo = at - (at - min) * k; hi = at + (max - at) * k;
    }
    st.zoomed = true;
    for (const c of st.charts) c.setScale("x", {min: lo, max: hi});
  }

  // Stacked panels filling the element (its data-height, its width); the last carries the x label.
  // panel: {x, ys: [array...], colors?, names?, label, logx?, logy?, markers?, xrange?, yrange?, marks?}
  function stack(el, panels, xlabel, empty) {
    let st = stacks.get(el);
    if (!panels.length) {
      if (st) st.charts.forEach(c => c.destroy());
      stacks.delete(el);
      el.innerHTML = `<div class="plot-empty">${empty || "no data yet"}</div>`;
      return;
    }
    const width = Math.max(300, el.clientWidth || +el.dataset.width || 600);
    const height = +el.dataset.height || 440;
    const key = panels.map(p => [p.label, p.ys.length, !!p.logy, !!p.logx, (p.colors || []).join(), p.x.length < 12].join("|")).join(";") + xlabel + width;
    if (!st || st.key !== key) {
      if (st) st.charts.forEach(c => c.destroy());
      el.innerHTML = "";
      st = {key, charts: [], panels, zoomed: false, syncKey: "mv" + Math.random().toString(36).slice(2)};
      stacks.set(el, st);
      const legend = 22, axis = 40;
      const each = Math.max(60, Math.floor((height - axis - legend * panels.length) / panels.length));
      panels.forEach((p, i) => st.charts.push(chart(el, st, p, i, panels.length, xlabel, width,
        each + (i === panels.length - 1 ? axis : 0))));
      el.ondblclick = () => {  // back to the whole range, every panel
        st.zoomed = false;
        st.charts.forEach(c => c.setData(c.data, true));
      };
      return;
    }
    st.panels = panels;
    panels.forEach((p, i) => st.charts[i].setData([p.x, ...p.ys], !st.zoomed));
  }

  return {stack, COLORS, fmt};
})();
