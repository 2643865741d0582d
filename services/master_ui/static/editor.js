// The test editor: form <-> TestSpec JSON (numbers travel as the text typed; the server
// validates), and the server's messages shown beside the fields they name.
"use strict";
const MVEditor = (() => {
  const AXES = ["x", "y", "z", "rx", "ry", "rz"];
  const TARGETS = ["x_mg", "y_mg", "z_mg", "rx_mrad_s2", "ry_mrad_s2", "rz_mrad_s2"];
  const UNITS = ["mg", "mg", "mg", "mrad/s²", "mrad/s²", "mrad/s²"];
  const PHASES = AXES.map(a => a + "_phase_deg");
  const FIELDS = [  // [group, field path, label, kind]
    ["tolerances", "alarm_pct", "alarm band (%)", "num"],
    ["tolerances", "abort_pct", "abort band (%)", "num"],
    ["tolerances", "peak_abort_mg", "peak abort (mg)", "num"],
    ["tolerances", "peak_abort_mrad_s2", "peak abort (mrad/s²)", "num"],
    ["timing", "ramp_s", "ramp (s)", "num"],
    ["timing", "settle_s", "settle (s)", "num"],
    ["timing", "dwell_s", "dwell (s)", "num"],
    ["identification", "identification.method", "method", ["stepped", "multisine"]],
    ["identification", "identification.level", "level (of peak force)", "num"],
    ["identification", "identification.settle_s", "settle (s)", "num"],
    ["identification", "identification.periods", "periods", "num"],
    ["iteration", "iteration.count", "iterations", "num"],
    ["iteration", "iteration.gain", "gain", "num"],
    ["iteration", "iteration.tolerance_pct", "tolerance (%)", "num"],
    ["iteration", "iteration.online", "online", "bool"],
  ];
  const DEFAULTS = {alarm_pct: 5, abort_pct: 30, ramp_s: 0.5, settle_s: 1, dwell_s: 2,
    "identification.method": "stepped", "identification.level": 0.25,
    "identification.settle_s": 1, "identification.periods": 20, "iteration.count": 0,
    "iteration.gain": 1, "iteration.tolerance_pct": 0.5, "iteration.online": false};
  const $ = id => document.getElementById(id);
  let nLines = 0;

  function el(tag, attrs, ...kids) {
    const e = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (k === "dataset") Object.assign(e.dataset, v); else if (k in e) e[k] = v; else e.setAttribute(k, v);
    }
    for (const k of kids) e.append(k);
    return e;
  }
  const errSpan = field => el("span", {className: "err", dataset: {errFor: field}});

  function buildFields() {
    const box = $("spec-fields");
    const groups = {};
    for (const [group, path, label, kind] of FIELDS) {
      if (!groups[group]) { groups[group] = el("fieldset", {}, el("legend", {}, group)); box.append(groups[group]); }
      let input;
      if (Array.isArray(kind)) input = el("select", {dataset: {field: path}}, ...kind.map(v => el("option", {value: v}, v)));
      else if (kind === "bool") input = el("input", {type: "checkbox", dataset: {field: path, kind: "bool"}});
      else input = el("input", {className: "num", dataset: {field: path}});
      groups[group].append(el("label", {}, label, input, errSpan(path)));
    }
    const sel = $("single-axis");
    AXES.forEach((a, i) => sel.append(el("option", {value: i}, a)));
  }

  function headRow() {
    const showPh = $("show-phases").checked;
    const cells = ["#", "freq (Hz)", ...AXES.map((a, i) => `${a} (${UNITS[i]})`)];
    if (showPh) cells.push(...AXES.map(a => `${a} phase (°)`));
    cells.push("");
    const tr = el("tr", {}, ...cells.map(c => el("th", {}, c)));
    $("lines-table").tHead.replaceChildren(tr);
  }

  function lineRow(i, line) {
    const showPh = $("show-phases").checked;
    const cell = f => {
      const path = `lines.${i}.${f}`;
      const has = line && line[f] !== undefined && (f === "freq_hz" || line[f] !== 0);
      const v = has ? String(line[f]) : "";
      return el("td", {}, el("input", {className: "num", value: v, dataset: {field: path}}), errSpan(path));
    };
    const fields = ["freq_hz", ...TARGETS, ...(showPh ? PHASES : [])];
    const del = el("button", {textContent: "×", title: "remove line"});
    del.addEventListener("click", () => { const s = collect(); s.lines.splice(i, 1); fill(s); });
    return el("tr", {}, el("td", {}, String(i), errSpan(`lines.${i}`)), ...fields.map(cell), el("td", {}, del));
  }

  function setLines(lines) {
    headRow();
    nLines = lines.length;
    $("lines-table").tBodies[0].replaceChildren(...lines.map((ln, i) => lineRow(i, ln)));
  }

  function setSingle(line) {
    line = line || {};
    let axis = TARGETS.findIndex(f => line[f]);
    if (axis < 0) axis = 0;
    $("single-freq").value = line.freq_hz !== undefined ? String(line.freq_hz) : "";
    $("single-axis").value = String(axis);
    $("single-amp").value = line[TARGETS[axis]] ? String(line[TARGETS[axis]]) : "";
    singleAxisChanged();
  }

  function singleAxisChanged() {
    const axis = +$("single-axis").value;
    const f = `lines.0.${TARGETS[axis]}`;
    $("single-amp").dataset.sfield = f;
    $("single-amp-err").dataset.serr = f;
    $("single-unit").textContent = UNITS[axis];
    activateSingle(mode() === "single");
  }

  // Only the visible editor carries field names, so every name is unique on the page.
  function activateSingle(on) {
    const box = $("single-editor");
    box.querySelectorAll("[data-sfield]").forEach(e => { if (on) e.dataset.field = e.dataset.sfield; else delete e.dataset.field; });
    box.querySelectorAll("[data-serr]").forEach(e => { if (on) e.dataset.errFor = e.dataset.serr; else delete e.dataset.errFor; });
  }

  // The editor shown: the select's value is already the new one when its change event
  // runs, so the mode whose fields are on the page is kept here (setMode).
  let shownMode = "multi";
  function mode() { return shownMode; }

  // A sweep's fields live in their own editor (sweep_editor.js); only the visible
  // editor's fields are collected, and a line test's become a sweep's (or back) empty.
  const SWEEP_START = {mode: "sweep", profile: [{axis: "x", breakpoints: [{freq_hz: 5, amp: 1}]}]};
  function setMode(m, spec) {
    const was = mode();
    spec = spec || collect();
    $("editor-mode").value = m;
    shownMode = m;
    $("single-editor").hidden = m !== "single";
    $("multi-editor").hidden = m !== "multi";
    $("sweep-editor").hidden = m !== "sweep";
    $("spec-fields").hidden = m === "sweep";
    if (m === "sweep") {
      activateSingle(false); setLines([]);
      MVSweepEditor.fill(spec.mode === "sweep" ? spec : {...SWEEP_START, name: spec.name});
      return;
    }
    if (spec.mode === "sweep" || was === "sweep") spec = {...spec, lines: spec.lines || []};
    spec.lines = spec.lines || [];
    if (m === "single") { setLines([]); setSingle(spec.lines[0]); }
    else { activateSingle(false); setLines(spec.lines.length ? spec.lines : [{}]); }
  }

  function setPath(obj, path, value) {
    const parts = path.split(".");
    let o = obj;
    parts.forEach((p, k) => {
      const last = k === parts.length - 1;
      const key = /^\d+$/.test(p) ? +p : p;
      if (last) { o[key] = value; return; }
      if (o[key] === undefined) o[key] = /^\d+$/.test(parts[k + 1]) ? [] : {};
      o = o[key];
    });
  }

  function getPath(obj, path) {
    return path.split(".").reduce((o, p) => (o === undefined || o === null ? undefined : o[p]), obj);
  }

  // The spec as the operator typed it: text of number fields unparsed, empty fields left out.
  function collect() {
    if (mode() === "sweep") {
      const name = $("f-name").value.trim(), description = $("f-description").value.trim();
      return {...(name ? {name} : {}), ...(description ? {description} : {}), ...MVSweepEditor.collect()};
    }
    const spec = {lines: []};
    const scope = [$("f-name"), $("f-description"), ...$("spec-fields").querySelectorAll("[data-field]"),
      ...(mode() === "single" ? $("single-editor") : $("multi-editor")).querySelectorAll("[data-field]")];
    for (const input of scope) {
      const path = input.dataset.field;
      if (input.dataset.kind === "bool") { setPath(spec, path, input.checked); continue; }
      const v = input.value.trim();
      if (v === "" && !/^lines\.\d+\.freq_hz$/.test(path)) continue;
      if (v === "") { setPath(spec, path.replace(/\.freq_hz$/, ".__empty"), true); continue; }
      setPath(spec, path, v);
    }
    spec.lines = spec.lines.filter(ln => ln !== undefined).map(ln => { delete ln.__empty; return ln; });
    return spec;
  }

  function fill(spec) {
    $("f-name").value = spec.name || "";
    $("f-description").value = spec.description || "";
    if (spec.mode === "sweep") { setMode("sweep", spec); clearIssues(); return; }
    if (mode() === "sweep") shownMode = $("editor-mode").value = "multi";
    for (const [, path, , kind] of FIELDS) {
      const input = document.querySelector(`#spec-fields [data-field="${path}"]`);
      let v = getPath(spec, path);
      if (v === undefined) v = DEFAULTS[path];
      if (kind === "bool") input.checked = !!v; else input.value = v === undefined || v === null ? "" : String(v);
    }
    const single = (spec.lines || []).length === 1 && TARGETS.filter(f => spec.lines[0][f]).length <= 1;
    setMode(mode() === "single" && single ? "single" : "multi", spec);
    clearIssues();
  }

  function clearIssues() {
    document.querySelectorAll("[data-err-for]").forEach(e => { e.textContent = ""; });
    document.querySelectorAll("input.invalid, select.invalid").forEach(e => e.classList.remove("invalid"));
  }

  // The first match outside a hidden editor: the line and the sweep editors share names
  // (ramp_s, settle_s, identification.level...), and only the visible one is the spec's.
  const shown = sel => [...document.querySelectorAll(sel)].find(e => !e.closest("[hidden]")) || null;

  // Show each issue beside the field it names (or its nearest named parent); several
  // issues of one field show the first and how many more there are.
  function showIssues(issues) {
    clearIssues();
    const unplaced = [];
    const byField = new Map();
    for (const {field, message} of issues) {
      if (!byField.has(field)) byField.set(field, []);
      byField.get(field).push(message);
    }
    for (const [field, messages] of byField) {
      let path = field, span = null;
      while (path && !(span = shown(`[data-err-for="${path}"]`))) {
        path = path.includes(".") ? path.slice(0, path.lastIndexOf(".")) : "";
      }
      const input = shown(`[data-field="${field}"]`) || (path && shown(`[data-field="${path}"]`));
      if (input) input.classList.add("invalid");
      // shown beside a parent (a sweep's breakpoint beside its list): say which part
      const part = path && path !== field ? field.slice(path.length + 1) + ": " : "";
      const text = part + messages[0] + (messages.length > 1 ? ` (and ${messages.length - 1} more)` : "");
      if (span) {
        span.textContent = (span.textContent ? span.textContent + "; " : "") + text;
        span.title = messages.join("\n");
      } else unplaced.push(`${field}: ${text}`);
    }
    return unplaced;
  }

  function init() {
    buildFields();
    MVSweepEditor.build();
    $("editor-mode").addEventListener("change", () => setMode($("editor-mode").value));
    $("single-axis").addEventListener("change", singleAxisChanged);
    $("show-phases").addEventListener("change", () => { if (mode() === "multi") setLines(collect().lines); });
    $("btn-add-line").addEventListener("click", () => { const s = collect(); s.lines.push({}); setLines(s.lines); });
    fill({name: "test", lines: [{freq_hz: 20, x_mg: 3}]});
  }

  return {init, collect, fill, showIssues, clearIssues, TARGETS, AXES};
})();
