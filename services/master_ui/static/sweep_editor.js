// The sweep editor (the test editor's "sine sweep" mode): form <-> SweepSpec JSON
// (proto/sweepspec.py). Numbers travel as the text typed and breakpoints as typed pairs
// "freq:amp, freq:amp": the server's pydantic model validates every field and its
// messages show beside the fields they name (MVEditor.showIssues).
"use strict";
const MVSweepEditor = (() => {
  const AXES = ["x", "y", "z", "rx", "ry", "rz"];
  const FIELDS = [  // [field path, label, kind, default shown when the spec has none]
    ["start_hz", "start (Hz)", "num", 5], ["end_hz", "end (Hz)", "num", 300],
    ["spacing", "spacing", ["log", "lin"], "log"],
    ["direction", "direction", ["up", "down", "up-down"], "up"],
    ["sweeps", "sweeps", "num", 1],
    ["alarm_db", "alarm band (± dB)", "num", 1], ["abort_db", "abort band (± dB)", "num", 3],
    ["cross_axis_alarm_db", "cross axes (dB)", "num", -20],
    ["compression", "compression", "num", 0.5], ["refine_frf", "refine FRF online", "bool", false],
    ["ramp_s", "ramp (s)", "num", 1], ["settle_s", "settle (s)", "num", 2],
    ["tracking_cycles", "tracking (cycles)", "num", 6], ["tracking_min_s", "tracking min (s)", "num", 0.1],
    ["peak_abort_mg", "peak abort (mg)", "num", null],
    ["peak_abort_mrad_s2", "peak abort (mrad/s²)", "num", null],
    ["identification.level", "identification level", "num", 0.25],
    ["identification.settle_s", "identification settle (s)", "num", 1],
    ["identification.periods", "identification periods", "num", 20],
  ];
  const RATES = [["rate_oct_min", "oct/min"], ["rate_hz_s", "Hz/s"], ["duration_s", "s per pass"]];
  const $ = id => document.getElementById(id);
  const el = (tag, attrs, ...kids) => {
    const e = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (k === "dataset") Object.assign(e.dataset, v); else if (k in e) e[k] = v; else e.setAttribute(k, v);
    }
    for (const k of kids) e.append(k);
    return e;
  };
  const errSpan = field => el("span", {className: "err", dataset: {errFor: field}});
  const input = (field, value, cls) => el("input", {className: cls || "num", value: value ?? "", dataset: {field}});
  const select = (field, options, value) => {
    const s = el("select", {dataset: {field}}, ...options.map(o => el("option", {value: o}, o)));
    s.value = value;
    return s;
  };

  // breakpoints as typed: "5:1, 100:2" <-> [{freq_hz, amp}] (text kept for the server,
  // which names a bad one: "5" has no amplitude, "5:1:2" an amplitude that is no number)
  const pairsText = bps => (bps || []).map(b => `${b.freq_hz}:${b.amp}`).join(", ");
  function pairs(text) {
    return text.split(",").map(s => s.trim()).filter(Boolean).map(s => {
      const [f, ...rest] = s.split(":").map(x => x.trim());
      return rest.length ? {freq_hz: f, amp: rest.join(":")} : {freq_hz: f};
    });
  }

  function build() {
    const box = $("sweep-fields");
    box.replaceChildren(...FIELDS.map(([path, label, kind]) => {
      const inp = Array.isArray(kind) ? select(path, kind, kind[0])
        : kind === "bool" ? el("input", {type: "checkbox", dataset: {field: path, kind: "bool"}}) : input(path, "");
      return el("label", {}, label, inp, errSpan(path));
    }));
    const kind = el("select", {id: "sweep-rate-kind"}, ...RATES.map(([f, u]) => el("option", {value: f}, u)));
    kind.addEventListener("change", () => { $("sweep-rate").dataset.field = kind.value; $("sweep-rate-err").dataset.errFor = kind.value; });
    box.prepend(el("label", {}, "rate", el("input", {className: "num", id: "sweep-rate", dataset: {field: "rate_oct_min"}}), kind,
      el("span", {className: "err", id: "sweep-rate-err", dataset: {errFor: "rate_oct_min"}})));
    $("btn-add-axis").addEventListener("click", () => {
      const s = collect();
      s.profile.push({axis: AXES.find(a => !s.profile.some(p => p.axis === a)) || "x", breakpoints: []});
      fill(s);
    });
    $("btn-add-response").addEventListener("click", () => {
      const s = collect();
      s.notching = s.notching || {};
      (s.notching.response = s.notching.response || []).push({channel: "z", limit: []});
      fill(s);
    });
  }

  function profileRow(i, p) {
    const del = el("button", {textContent: "×", title: "remove axis"});
    del.addEventListener("click", () => { const s = collect(); s.profile.splice(i, 1); fill(s); });
    const f = k => `profile.${i}.${k}`;
    return el("tr", {}, el("td", {}, select(f("axis"), AXES, p.axis || "x"), errSpan(f("axis")), errSpan(`profile.${i}`)),
      el("td", {}, input(f("breakpoints"), pairsText(p.breakpoints), "wide"), errSpan(f("breakpoints"))),
      el("td", {}, select(f("interpolation"), ["loglog", "step"], p.interpolation || "loglog")),
      el("td", {}, input(f("phase_deg"), p.phase_deg ?? ""), errSpan(f("phase_deg"))), el("td", {}, del));
  }

  function responseRow(i, r) {
    const del = el("button", {textContent: "×", title: "remove limit"});
    del.addEventListener("click", () => { const s = collect(); s.notching.response.splice(i, 1); fill(s); });
    const f = k => `notching.response.${i}.${k}`;
    return el("tr", {}, el("td", {}, input(f("channel"), r.channel || "", "num"), errSpan(f("channel"))),
      el("td", {}, input(f("limit"), pairsText(r.limit), "wide"), errSpan(f("limit"))), el("td", {}, del));
  }

  function fill(spec) {
    for (const [path, , kind, dflt] of FIELDS) {
      const inp = document.querySelector(`#sweep-fields [data-field="${path}"]`);
      const v = path.split(".").reduce((o, k) => (o == null ? undefined : o[k]), spec);
      if (kind === "bool") inp.checked = !!(v ?? dflt); else inp.value = String(v ?? dflt ?? "");
    }
    const rate = RATES.map(r => r[0]).find(f => spec[f] !== undefined && spec[f] !== null) || "rate_oct_min";
    $("sweep-rate-kind").value = rate;
    $("sweep-rate").dataset.field = rate; $("sweep-rate-err").dataset.errFor = rate;
    $("sweep-rate").value = spec[rate] ?? (rate === "rate_oct_min" ? 2 : "");
    $("sweep-profile").tBodies[0].replaceChildren(...(spec.profile || []).map((p, i) => profileRow(i, p)));
    const n = spec.notching || {};
    $("sweep-leg-force").value = pairsText(n.leg_force_n);
    $("sweep-response").tBodies[0].replaceChildren(...(n.response || []).map((r, i) => responseRow(i, r)));
  }

  // The spec as typed: empty fields left out (the model's defaults), breakpoints as pairs.
  function collect() {
    const spec = {mode: "sweep", profile: []};
    for (const inp of $("sweep-editor").querySelectorAll("[data-field]")) {
      const path = inp.dataset.field;
      let v = inp.dataset.kind === "bool" ? inp.checked : inp.value.trim();
      if (v === "") continue;
      if (/(breakpoints|limit|leg_force_n)$/.test(path)) v = pairs(v);
      const parts = path.split(".");
      let o = spec;
      parts.forEach((p, k) => {
        const key = /^\d+$/.test(p) ? +p : p;
        if (k === parts.length - 1) { o[key] = v; return; }
        if (o[key] === undefined) o[key] = /^\d+$/.test(parts[k + 1]) ? [] : {};
        o = o[key];
      });
    }
    // an empty row stays (as {}): the server names it, and every index matches its row
    spec.profile = Array.from(spec.profile, p => p || {});
    // a sweep identifies its whole band with the multisine (the model refuses another)
    if (spec.identification) spec.identification.method = "multisine";
    if (spec.notching) {
      const n = spec.notching;
      if (n.response) n.response = Array.from(n.response, r => r || {});
      if (!(n.leg_force_n || []).length && !(n.response || []).length) delete spec.notching;
    }
    return spec;
  }

  return {build, fill, collect};
})();
