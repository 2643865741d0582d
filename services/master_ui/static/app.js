// The master page: live frames over a WebSocket, panels from the JSON API, run control.
"use strict";
(() => {
  const $ = id => document.getElementById(id);
  const LABELS = ["ATx (mg)", "ATy (mg)", "ATz (mg)", "ARx (mrad/s²)", "ARy (mrad/s²)", "ARz (mrad/s²)"];
  const BUSY = new Set(["IDENTIFYING", "RAMP_UP", "RUNNING", "RAMP_DOWN"]);
  const state = {versions: {}, presets: {}, status: null, frf: null, ws: null};

  const esc = s => String(s).replace(/[&<>"']/g, c => ({"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;"}[c]));
  const kv = (table, rows) => {
    table.innerHTML = rows.map(([k, v]) => `<tr><th>${esc(k)}</th><td>${v}</td></tr>`).join("");
  };
  const num = (v, d = 1) => (v === null || v === undefined ? "-" : (+v).toFixed(d));

  async function api(path, body) {
    const opts = body === undefined ? {} : {method: "POST", headers: {"Content-Type": "application/json"}, body: JSON.stringify(body)};
    const r = await fetch(path, opts);
    let data = null;
    try { data = await r.json(); } catch (e) { data = null; }
    return {status: r.status, data};
  }

  // --- status -----------------------------------------------------------------------------
  function onStatus(f) {
    state.status = f;
    const svc = Object.entries(f.services).map(([s, on]) => [s, `<span class="dot ${on ? "on" : ""}"></span>${on ? "alive" : "absent"}`]);
    kv($("services-table"), svc);
    const c = f.controller;
    const seq = $("seq-state");
    if (c) {
      seq.textContent = c.sequencer_state;
      seq.className = "badge " + (c.sequencer_state === "FAULT" || c.sequencer_state === "ABORTED" ? "fault" : BUSY.has(c.sequencer_state) ? "busy" : "on");
      $("phase").textContent = (c.test_name ? c.test_name + " · " : "") + (c.phase || "") + (c.fault_cause ? " · " + c.fault_cause : "");
      $("progress").value = c.progress || 0;
      kv($("controller-table"), [["runtime", esc(c.runtime_state)], ["I/O", esc(c.io_state)],
        ["sequencer", esc(c.sequencer_state)], ["test", esc(c.test_name || "-")], ["phase", esc(c.phase || "-")],
        ["progress", num(100 * (c.progress || 0), 0) + " %"], ["pace", esc(c.pace) + ", B = " + c.block_ticks],
        ["emulated time", num(c.k / 5000, 2) + " s"], ["fault", esc(c.fault_cause || "-")]]);
      const t = c.task;
      kv($("task-table"), [["cycle count", t.cycle_count], ["last exec", num(t.last_exec_us) + " µs"],
        ["max exec", num(t.max_exec_us) + " µs"], ["exceed counter", `<b id="exceed-count">${t.exceed_count}</b>`],
        ["lateness p50 / p99 / max", `${num(t.lateness_p50_us)} / ${num(t.lateness_p99_us)} / ${num(t.lateness_max_us)} µs`]]);
      kv($("counters-table"), Object.entries(c.counters || {}).map(([k, v]) => [k, v]));
    } else {
      seq.textContent = "controller absent"; seq.className = "badge off";
      $("controller-table").innerHTML = ""; $("task-table").innerHTML = "";
    }
    const d = f.daq_status, p = f.plant_status, u = f.ui;
    kv($("daq-table"), [
      ["DAQ cond / valid", d ? `${num(d.cond, 2)} / ${d.valid}` : "-"],
      ["excluded channels", d ? esc(JSON.stringify(d.excluded_channels)) : "-"],
      ["recording", d ? esc(d.recording || "-") : "-"],
      ["DAQ blocks in / gaps", d ? `${d.blocks_in} / ${d.gaps}` : "-"],
      ["plant blocks / stale dropped", p ? `${p.blocks_in} / ${p.stale_dropped}` : "-"],
      ["plant watchdog / free running", p ? `${p.watchdog_tripped} / ${p.free_running}` : "-"],
      ["UI browsers / frames dropped", `${u.ws_clients} / ${u.ws_dropped}`],
      ["UI commands sent", `<span id="commands-sent">${u.commands_sent}</span>`],
      ["decode errors", esc(JSON.stringify({...(d ? d.decode_errors : {}), ...(p ? p.decode_errors : {}), ...u.decode_errors}))]]);
    for (const [name, on] of Object.entries(f.buttons)) {
      const b = $("btn-" + name);
      if (b) b.disabled = !on;
    }
    const box = $("events");
    for (const e of f.events) {
      const line = document.createElement("div");
      line.className = e.severity;
      line.textContent = `${e.k !== null && e.k !== undefined ? (e.k / 5000).toFixed(2) + " s" : new Date(e.wall * 1000).toLocaleTimeString()} ${e.source}/${e.kind}: ${e.message}`;
      box.prepend(line);
    }
    while (box.childNodes.length > 300) box.lastChild.remove();
    for (const [k, v] of Object.entries(f.versions)) {
      if (state.versions[k] !== v) { state.versions[k] = v; refresh(k); }
    }
  }

  function refresh(what) {
    if (what === "plant_info") loadRig();
    if (what === "frf") loadFrf();
    if (what === "results") loadResults();
    if (what === "runs" || what === "results") loadHistory();
  }

  // --- live plots -------------------------------------------------------------------------
  function onLive(f) {
    const tp = $("time-plot"), sp = $("spectrum-plot");
    if (f.time) {
      const x = f.time.t_s.map(t => t + f.time.t0_s);
      MVPlot.stack(tp, f.time.y.map((ys, i) => ({x, ys: [ys], label: LABELS[i], colors: ["#1f4e79"]})), "time (s)");
      $("live-info").textContent = `${f.source === "dwell" ? "last dwell" : "live"}: window ${f.window_s.toFixed(3)} s ending at ${(x[x.length - 1] || 0).toFixed(2)} s`;
    } else MVPlot.stack(tp, [], "", "waiting for daq/stream");
    if (f.spectrum) {
      const logy = $("spec-log").checked;
      MVPlot.stack(sp, f.spectrum.y.map((ys, i) => ({x: f.spectrum.f_hz, ys: [ys], label: LABELS[i], logy, colors: ["#7a1f1f"]})), "frequency (Hz)");
    } else MVPlot.stack(sp, [], "", "waiting for daq/spectrum");
  }

  function connect() {
    const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`);
    state.ws = ws;
    ws.onopen = () => { $("link-state").textContent = "connected"; $("link-state").className = "badge on"; sendWindow(); };
    ws.onclose = () => { $("link-state").textContent = "disconnected"; $("link-state").className = "badge off"; setTimeout(connect, 1000); };
    ws.onmessage = ev => {
      const f = JSON.parse(ev.data);
      if (f.type === "status") onStatus(f);
      else if (f.type === "live") onLive(f);
      else if (f.type === "hello") $("rig-name").textContent = "rig " + f.rig;
    };
  }
  function sendWindow() {
    const w = $("window").value;
    if (state.ws && state.ws.readyState === 1) state.ws.send(JSON.stringify({window_s: w ? +w : null, hold: $("hold").value}));
  }

  // --- rig, FRF, results, history ---------------------------------------------------------
  async function loadRig() {
    const {data: r} = await api("/api/plant");
    if (!r) return;
    const L = r.limits;
    kv($("rig-table"), [["rig", esc(r.rig)], ["kind", esc(r.kind)], ["band", `${r.band_hz[0]} – ${r.band_hz[1]} Hz`],
      ["tick rate", r.tick_rate_hz + " Hz"], ["peak / continuous force", `${L.peak_force_n} / ${L.continuous_force_n} N`],
      ["stroke", `±${(L.stroke_m * 1e3).toFixed(2)} mm`], ["max leg speed", `${(L.max_speed_m_s * 1e3).toFixed(1)} mm/s`],
      ["watchdog", r.watchdog_s * 1e3 + " ms"], ["seed", r.seed], ["software", esc(r.software_version || "-")],
      ["modes", (r.modes || []).length ? r.modes.map(x => `${x.freq_hz.toFixed(4)} Hz (${esc(x.dominant)})`).join(", ") : "not reported by this plant"]]);
    $("channels-table").innerHTML = "<tr><th>name</th><th>position (mm)</th><th>direction</th><th>V/(m/s²)</th><th>range (V)</th><th>bits</th></tr>" +
      r.channels.map(c => `<tr><td class=l>${esc(c.name)}</td><td>${c.position_m.map(v => (v * 1e3).toFixed(1)).join(", ")}</td><td>${c.direction.map(v => v.toFixed(3)).join(", ")}</td><td>${c.sensitivity_v_per_m_s2.toPrecision(4)}</td><td>${c.range_v}</td><td>${c.bits}</td></tr>`).join("");
    $("jacobian-table").innerHTML = r.jacobian.map(row => "<tr>" + row.map(v => `<td>${v.toFixed(4)}</td>`).join("") + "</tr>").join("");
    $("rig-toml").textContent = r.rig_toml || "(not given)";
  }

  async function loadFrf() {
    const {data: f} = await api("/api/frf");
    state.frf = f;
    drawFrf();
  }
  function drawFrf() {
    const f = state.frf, cv = $("frf-plot");
    if (!f) { MVPlot.stack(cv, [], "", "no FRF yet: identify"); return; }
    const i = +$("frf-out").value || 0, leg = $("frf-leg").value;
    const legs = leg === "all" ? [0, 1, 2, 3, 4, 5] : [+leg];
    const n = f.freqs_hz.length;
    $("frf-info").textContent = `${f.method}, ${n} lines, ${f.emulated_s.toFixed(1)} s emulated; cond ${Math.min(...f.cond).toFixed(1)} – ${Math.max(...f.cond).toFixed(1)}`;
    const col = legs.map(j => MVPlot.COLORS[j]);
    const panels = [
      {x: f.freqs_hz, ys: legs.map(j => f.mag[i][j]), colors: col, logy: true, label: `|H| ${LABELS[i].split(" ")[0]} per leg (SI/N)`},
      {x: f.freqs_hz, ys: legs.map(j => f.phase_deg[i][j]), colors: col, label: "phase (deg)", yrange: [-190, 190]},
      {x: f.freqs_hz, ys: [f.cond], colors: ["#444"], logy: true, label: "condition number"},
    ];
    if (f.coherence) panels.push({x: f.freqs_hz, ys: legs.map(j => f.coherence[i][j]), colors: col, label: "coherence", yrange: [0, 1.05]});
    MVPlot.stack(cv, panels, "frequency (Hz)");
  }

  async function loadResults() {
    const {data: r} = await api("/api/results");
    const body = $("results-table").tBodies[0];
    if (!r) { body.innerHTML = ""; return; }
    $("results-info").textContent = `${r.test} · run ${r.run_uid} · iteration ${r.iteration}${r.final ? " (final)" : ""}`;
    body.innerHTML = r.rows.map(x => `<tr><td class=l>${esc(x.test)}</td><td class=l>${esc(x.axis)}</td><td>${x.freq_hz}</td>
      <td>${num(x.target, 2)}</td><td>${num(x.actual, 2)}</td><td class=l>${esc(x.unit)}</td><td class="error-pct">${num(x.error_pct, 2)}</td>
      <td>${num(x.offaxis_pct, 2)}</td><td class="${x.passed ? "pass" : x.status === "uncertain" ? "uncertain" : "fail"}" title="u ${num(x.uncertainty, 3)} ${esc(x.unit)}, window ${x.window_s} s">${esc(x.status.toUpperCase())}</td></tr>`).join("");
  }

  async function loadHistory() {
    const {data: h} = await api("/api/history");
    if (!h) return;
    $("history-info").textContent = "recordings in " + h.recordings_dir;
    $("history-table").tBodies[0].innerHTML = h.runs.map(r => `<tr><td class=l>${esc(r.test)}</td><td class=l>${esc(r.kind || "")}</td><td class=l>${esc(r.run_uid)}</td>
      <td class=l>${esc(r.exit_status || "running")}${r.reason ? ": " + esc(r.reason) : ""}</td><td>${r.max_error_pct === null ? "-" : num(r.max_error_pct, 2)}</td>
      <td class=l>${r.recording ? `<a href="/api/recordings/${encodeURIComponent(r.recording)}" download>${esc(r.recording)}</a>` : "-"}</td>
      <td class=l><a href="${r.report}" download>report</a></td></tr>`).join("");
  }

  // --- presets and editor -------------------------------------------------------------------
  async function loadPresets() {
    const {data} = await api("/api/presets");
    state.presets = data || {};
    const sel = $("preset");
    for (const name of Object.keys(state.presets)) sel.append(new Option(name, name));
  }
  function presetChanged() {
    const rows = state.presets[$("preset").value] || [];
    $("preset-row-label").hidden = rows.length <= 1;
    $("preset-row").replaceChildren(...rows.map((s, i) => new Option(`${i + 1}: ${s.name}`, i)));
  }
  function applyPreset() {
    const rows = state.presets[$("preset").value];
    if (!rows) return;
    MVEditor.fill(rows[+$("preset-row").value || 0]);
    $("editor-message").textContent = `preset ${$("preset").value} applied (not loaded yet)`;
    $("editor-message").className = "message";
  }

  function showVerdict(v, okText) {
    const unplaced = MVEditor.showIssues(v.issues || []);
    const msg = $("editor-message");
    const notes = (v.notes || []).join("\n");
    if (v.issues && v.issues.length) {
      msg.textContent = "not sent: " + v.issues.length + " problem(s)" + (unplaced.length ? "\n" + unplaced.join("\n") : "");
      msg.className = "message error";
    } else { msg.textContent = okText + (notes ? "\n" + notes : ""); msg.className = "message ok"; }
  }

  async function validateOnly() {
    const {data} = await api("/api/validate", {spec: MVEditor.collect()});
    if (data) showVerdict(data, "valid");
  }

  async function command(name) {
    const body = {};
    if (["load", "identify", "start"].includes(name)) body.spec = MVEditor.collect();
    if (name === "identify") body.method = $("ident-method").value || body.spec.identification?.method || "stepped";
    if (name === "start") {
      const it = $("start-iterations").value.trim();
      if (it !== "") body.iterations = /^\d+$/.test(it) ? +it : it;
    }
    const out = $("cmd-message");
    out.textContent = name + " …"; out.className = "message";
    const {status, data} = await api("/api/cmd/" + name, body);
    if (!data) { out.textContent = `${name}: HTTP ${status}`; out.className = "message error"; return; }
    const failed = (data.steps || []).find(s => !s.ok);
    if (failed && failed.cmd === "load_test" && !data.error) data.error = failed.error;
    if (data.issues) { showVerdict(data, ""); out.textContent = `${name}: not sent (invalid test)`; out.className = "message error"; return; }
    MVEditor.clearIssues();
    if (data.ok) { out.textContent = `${name}: ok`; out.className = "message ok"; $("editor-message").textContent = ""; }
    else {
      out.textContent = `${name} refused: ${data.error}${data.field ? " [" + data.field + "]" : ""}`;
      out.className = "message error";
      if (data.field) MVEditor.showIssues([{field: data.field.replace(/^spec\./, ""), message: "controller: " + data.error}]);
    }
  }

  function init() {
    MVEditor.init();
    const out = ["x", "y", "z", "rx", "ry", "rz"];
    out.forEach((a, i) => $("frf-out").append(new Option(a, i)));
    [1, 2, 3, 4, 5, 6].forEach(j => $("frf-leg").append(new Option("leg " + j, j - 1)));
    $("frf-out").addEventListener("change", drawFrf);
    $("frf-leg").addEventListener("change", drawFrf);
    $("window").addEventListener("change", sendWindow);
    $("hold").addEventListener("change", sendWindow);
    $("preset").addEventListener("change", presetChanged);
    $("btn-apply-preset").addEventListener("click", applyPreset);
    $("btn-validate").addEventListener("click", validateOnly);
    document.querySelectorAll("button[data-cmd]").forEach(b => {
      b.disabled = true;
      b.addEventListener("click", () => command(b.dataset.cmd));
    });
    MVPlot.stack($("time-plot"), [], "", "waiting for daq/stream");
    MVPlot.stack($("spectrum-plot"), [], "", "waiting for daq/spectrum");
    drawFrf();
    loadPresets();
    loadRig(); loadFrf(); loadResults(); loadHistory();
    connect();
  }
  init();
})();
