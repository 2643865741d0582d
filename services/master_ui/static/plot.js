// Small canvas plotter (no dependencies): stacked panels of line series, linear or log y.
"use strict";
const MVPlot = (() => {
  const COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b"];

  function niceStep(span, n) {
    const raw = span / Math.max(n, 1);
    const mag = Math.pow(10, Math.floor(Math.log10(raw)));
    const f = raw / mag;
    return (f < 1.5 ? 1 : f < 3 ? 2 : f < 7 ? 5 : 10) * mag;
  }

  function ticks(lo, hi, n) {
    if (!(hi > lo)) return [lo];
    const step = niceStep(hi - lo, n);
    const out = [];
    for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) out.push(Math.abs(v) < step * 1e-9 ? 0 : v);
    return out;
  }

  // A tick label with as many decimals as the tick step needs (90.15, 90.20, ...).
  function fmt(v, step) {
    const a = Math.abs(v);
    if (a === 0) return "0";
    if (a >= 1e5 || a < 1e-4) return v.toExponential(1);
    if (step) return v.toFixed(Math.max(0, Math.min(6, -Math.floor(Math.log10(step) + 1e-9))));
    return +v.toPrecision(3) + "";
  }

  function range(series, logy) {
    let lo = Infinity, hi = -Infinity;
    for (const ys of series) for (const v of ys) {
      if (v === null || !isFinite(v) || (logy && v <= 0)) continue;
      if (v < lo) lo = v; if (v > hi) hi = v;
    }
    if (!isFinite(lo)) return logy ? [1e-3, 1] : [-1, 1];
    if (logy) return [Math.pow(10, Math.floor(Math.log10(lo))), Math.pow(10, Math.ceil(Math.log10(hi)))];
    if (hi === lo) { const d = Math.abs(hi) || 1; return [lo - d, hi + d]; }
    const pad = 0.06 * (hi - lo);
    return [lo - pad, hi + pad];
  }

  // panel: {x, ys:[array...], colors?, label, logy?, markers?, xlabel?, xrange?}
  function drawPanel(ctx, box, p) {
    const {x0, y0, w, h} = box;
    const logy = !!p.logy;
    const [ylo, yhi] = p.yrange || range([...p.ys, (p.marks || []).map(mk => mk.abort ? mk.abort[1] : mk.y)], logy);
    const xs = p.x;
    const xlo = p.xrange ? p.xrange[0] : (xs.length ? xs[0] : 0);
    const xhi = p.xrange ? p.xrange[1] : (xs.length ? xs[xs.length - 1] : 1);
    const ty = v => logy ? Math.log10(Math.max(v, 1e-300)) : v;
    const [a, b] = [ty(ylo), ty(yhi)];
    const X = v => x0 + (v - xlo) / ((xhi - xlo) || 1) * w;
    const Y = v => y0 + h - (ty(v) - a) / ((b - a) || 1) * h;
    ctx.strokeStyle = "#999"; ctx.lineWidth = 1; ctx.strokeRect(x0, y0, w, h);
    ctx.font = "10px sans-serif"; ctx.fillStyle = "#444";
    ctx.textAlign = "right"; ctx.textBaseline = "middle";
    const yt = logy ? Array.from({length: Math.round(b - a) + 1}, (_, i) => Math.pow(10, a + i)) : ticks(ylo, yhi, 3);
    const ystep = logy || yt.length < 2 ? 0 : yt[1] - yt[0];
    ctx.strokeStyle = "#e5e5e5";
    for (const v of yt) {
      const yy = Y(v);
      if (yy < y0 - 1 || yy > y0 + h + 1) continue;
      ctx.beginPath(); ctx.moveTo(x0, yy); ctx.lineTo(x0 + w, yy); ctx.stroke();
      ctx.fillText(fmt(v, ystep), x0 - 3, yy);
    }
    ctx.textAlign = "center"; ctx.textBaseline = "top";
    const xt = ticks(xlo, xhi, 6);
    const xstep = xt.length > 1 ? xt[1] - xt[0] : 0;
    for (const v of xt) {
      const xx = X(v);
      ctx.beginPath(); ctx.moveTo(xx, y0); ctx.lineTo(xx, y0 + h); ctx.stroke();
      if (p.showX !== false) ctx.fillText(fmt(v, xstep), xx, y0 + h + 2);
    }
    ctx.save(); ctx.beginPath(); ctx.rect(x0, y0, w, h); ctx.clip();
    p.ys.forEach((ys, k) => {
      ctx.strokeStyle = ctx.fillStyle = (p.colors || COLORS)[k % 6]; ctx.lineWidth = 1.2;
      if (p.markers || xs.length < 12) {
        for (let i = 0; i < ys.length; i++) {
          if (ys[i] === null || !isFinite(ys[i])) continue;
          ctx.fillRect(X(xs[i]) - 2, Y(ys[i]) - 2, 4, 4);
        }
      }
      ctx.beginPath();
      let pen = false;
      for (let i = 0; i < ys.length; i++) {
        const v = ys[i];
        if (v === null || !isFinite(v) || (logy && v <= 0)) { pen = false; continue; }
        if (pen) ctx.lineTo(X(xs[i]), Y(v)); else { ctx.moveTo(X(xs[i]), Y(v)); pen = true; }
      }
      ctx.stroke();
    });
    // target marks: a diamond at the target, the alarm band (thick) and abort band (thin)
    for (const mk of p.marks || []) {
      const xx = X(mk.x);
      for (const [band, color, wdt] of [[mk.abort, "#cf222e", 1], [mk.alarm, "#bf8700", 4]]) {
        if (!band) continue;
        ctx.strokeStyle = color; ctx.lineWidth = wdt; ctx.beginPath();
        ctx.moveTo(xx, Y(Math.max(band[0], logy ? 1e-300 : band[0]))); ctx.lineTo(xx, Y(band[1])); ctx.stroke();
      }
      ctx.fillStyle = "#d0006f"; ctx.beginPath();
      const yy = Y(mk.y);
      ctx.moveTo(xx, yy - 5); ctx.lineTo(xx + 5, yy); ctx.lineTo(xx, yy + 5); ctx.lineTo(xx - 5, yy); ctx.closePath(); ctx.fill();
    }
    ctx.restore();
    ctx.fillStyle = "#222"; ctx.textAlign = "left"; ctx.textBaseline = "top";
    ctx.font = "bold 11px sans-serif";
    ctx.fillText(p.label || "", x0 + 4, y0 + 2);
  }

  // Stacked panels filling the canvas; the last panel carries the x label.
  function stack(canvas, panels, xlabel, empty) {
    const ctx = canvas.getContext("2d");
    const W = canvas.width, H = canvas.height;
    ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, W, H);
    if (!panels.length) {
      ctx.fillStyle = "#888"; ctx.font = "13px sans-serif"; ctx.textAlign = "center";
      ctx.fillText(empty || "no data yet", W / 2, H / 2); return;
    }
    const left = 58, right = 8, top = 6, bottom = 28, gap = 6;
    const ph = (H - top - bottom - gap * (panels.length - 1)) / panels.length;
    panels.forEach((p, i) => {
      drawPanel(ctx, {x0: left, y0: top + i * (ph + gap), w: W - left - right, h: ph},
        {...p, showX: p.showX !== undefined ? p.showX : i === panels.length - 1});
    });
    ctx.fillStyle = "#333"; ctx.font = "11px sans-serif"; ctx.textAlign = "center"; ctx.textBaseline = "bottom";
    ctx.fillText(xlabel || "", left + (W - left - right) / 2, H - 1);
  }

  return {stack, drawPanel, COLORS, fmt};
})();
