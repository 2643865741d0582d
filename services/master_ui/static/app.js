// The master page: live frames over a WebSocket, panels from the JSON API, run control.
"use strict";
(() => {
  const $ = id => document.getElementById(id);
  const NAMES = ["ATx", "ATy", "ATz", "ARx", "ARy", "ARz"];
  const AXES = ["x", "y", "z", "rx", "ry", "rz"];
  const BUSY = new Set(["IDENTIFYING", "RAMP_UP", "RUNNING", "RAMP_DOWN"]);
  // Operator units: frames come in mg and mrad/s²; the page shows the units chosen here.
  const UNIT = {"mg": 1, "g": 1e-3, "m/s²": 9.80665e-3, "mrad/s²": 1, "rad/s²": 1e-3};
  const state = {versions: {}, presets: {}, profiles: {}, status: null, frf: null, ws: null,
    lastEvent: 0, loaded: "", clean: "", rig: null, run: null, results: null, live: null};
  // This tab's station id: kept across reloads of the tab (sessionStorage), new per tab.
  const STATION = sessionStorage.getItem("mv-station") || (() => {
    const id = Array.from(crypto.getRandomValues(new Uint8Array(8)), b => b.toString(16).padStart(2, "0")).join("");
    sessionStorage.setItem("mv-station", id); return id; })();
  const unitOf = i => $(i < 3 ? "units-trans" : "units-rot").value;
  const scale = i => UNIT[unitOf(i)];
  const label = i => `${NAMES[i]} (${unitOf(i)})`;

  const esc = s => String(s).replace(/[&<>"']/g, c => ({"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;"}[c]));
  const kv = (table, rows) => {
    table.innerHTML = rows.map(([k, v]) => `<tr><th>${esc(k)}</th><td>${v}</td></tr>`).join("");
  };
  const num = (v, d = 1) => (v === null || v === undefined ? "-" : (+v).toFixed(d));

  async function api(path, body) {
    const opts = body === undefined ? {} : {method: "POST", body: JSON.stringify(body),
      headers: {"Content-Type": "application/json", "X-Microvib-Station": STATION}};
    const r = await fetch(path, opts);
    let data = null;
    try { data = await r.json(); } catch (e) { data = null; }
    return {status: r.status, data};
  }

  // --- status -----------------------------------------------------------------------------
  // A block handler's statistics (proto/loopstats.py): execution per block, blocks that took
  // longer than their ticks, and in realtime the arrival lateness against the fastest transit.
  function loopText(l, pace) {
    if (!l) return "-";
    const exec = `exec ${num(l.last_exec_us)} / max this run ${num(l.max_exec_run_us)} µs, exceeds ${l.exceed_count}`;
    return pace === "realtime" ? `${exec}; lateness p50 / p99 / max ${num(l.lateness_p50_us)} / ${num(l.lateness_p99_us)} / ${num(l.lateness_max_us)} µs` : exec;
  }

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
        ["max exec this run", `<span id="max-exec-run">${num(t.max_exec_run_us)}</span> µs`],
        ["max exec since start-up", num(t.max_exec_us) + " µs (includes start-up and warm-up)"],
        ["exceed counter", `<b id="exceed-count">${t.exceed_count}</b>`],
        ...(c.pace === "realtime" ? [["lateness p50 / p99 / max", `${num(t.lateness_p50_us)} / ${num(t.lateness_p99_us)} / ${num(t.lateness_max_us)} µs`]]
          : [["lateness", `not applicable (${esc(c.pace)} pacing has no deadlines)`]])]);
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
      ["plant drive handler", loopText(p && p.loop, c && c.pace)],
      ["DAQ sensor handler", loopText(d && d.loop, c && c.pace)],
      ["UI browsers / frames dropped", `${u.ws_clients} / ${u.ws_dropped}`],
      ["UI commands sent", `<span id="commands-sent">${u.commands_sent}</span>`],
      ["decode errors", esc(JSON.stringify({...(d ? d.decode_errors : {}), ...(p ? p.decode_errors : {}), ...u.decode_errors}))]]);
    const ctl = f.control || {held: false, holder: "-"};
    const mine = ctl.held && ctl.holder === STATION.slice(0, 8);
    const observer = ctl.held && !mine;
    $("control-state").textContent = mine ? "control: this station" : ctl.held ? `observing (station ${ctl.holder} has control)` : "control: free";
    $("control-state").className = "badge " + (mine ? "on" : ctl.held ? "busy" : "");
    $("btn-take").hidden = !observer;
    for (const [name, on] of Object.entries(f.buttons)) {
      const b = $("btn-" + name);
      if (b) b.disabled = !on || observer;
    }
    if (f.events.length && f.events[0].id > state.lastEvent + 1 && state.lastEvent) loadEvents();
    else addEvents(f.events);
    state.run = f.run;
    $("loaded-name").textContent = f.loaded_test || "(none)";
    showRun(f);
    for (const [k, v] of Object.entries(f.versions)) {
      if (state.versions[k] !== v) { state.versions[k] = v; refresh(k); }
    }
  }

  function addEvents(events) {
    const box = $("events");
    for (const e of events) {
      if (e.id <= state.lastEvent) continue;
      state.lastEvent = e.id;
      const line = document.createElement("div");
      line.className = e.severity;
      const when = e.k !== null && e.k !== undefined ? (e.k / 5000).toFixed(2) + " s" : e.wall ? new Date(e.wall * 1000).toLocaleTimeString() : "";
      line.textContent = `${when} ${e.source}/${e.kind}: ${e.message}`;
      box.prepend(line);
    }
    while (box.childNodes.length > 500) box.lastChild.remove();
  }
  async function loadEvents() {
    const {data} = await api("/api/events?since=" + state.lastEvent);
    if (data) addEvents(data.events);
  }

  // --- run view: state, test, phase, fill notes, per-line errors, leg meters ------------------
  function showRun(f) {
    const c = f.controller, r = f.run;
    $("run-title").textContent = r ? `${r.kind || "run"} ${r.run_uid}` : "no run yet";
    kv($("run-table"), [["state", esc(c ? c.sequencer_state : "controller absent")],
      ["test", esc(r ? r.test : f.loaded_test || "-")], ["run id", esc(r ? r.run_uid : "-")],
      ["phase", esc(c ? c.phase || "-" : "-")], ["progress", c ? num(100 * (c.progress || 0), 0) + " %" : "-"],
      ["exit", esc(r && r.exit_status ? r.exit_status : r ? "running" : "-")]]);
    const fill = (r && r.frf_fill || []).filter(n => n.method !== "measured");
    $("fill-notes").textContent = fill.length ? "FRF not measured at every test line (Identify first to measure them):\n" +
      fill.map(n => `${(+n.freq_hz).toFixed(3)} Hz: ${n.method}${n.note ? " (" + n.note + ")" : ""}`).join("\n") : "";
    $("fill-notes").className = "message" + (fill.length ? " error" : "");
    meters(f.plant_status);
    if (r && r.kind === "test" && (!state.results || state.results.run_uid !== r.run_uid)) clearResults(r);
  }
  function meter(v, lim) {
    if (v === undefined || v === null || !lim) return "-";
    const frac = Math.min(1, v / lim), cls = frac >= 1 ? "over" : frac >= 0.8 ? "warn" : "";
    return `<div class="meter ${cls}" title="${v.toPrecision(3)} of ${lim.toPrecision(3)}"><span style="width:${(100 * frac).toFixed(1)}%"></span><em>${(100 * v / lim).toFixed(1)} %</em></div>`;
  }
  function meters(p) {
    const L = state.rig && state.rig.limits;
    const rows = [];
    for (let j = 0; j < 6; j++) {
      const has = p && p.leg_force_n && p.leg_force_n.length === 6;
      rows.push(`<tr><td>${j + 1}</td><td>${has ? meter(p.leg_force_n[j], L && L.peak_force_n) : "-"}</td>` +
        `<td>${has ? meter(p.leg_stroke_m[j], L && L.stroke_m) : "-"}</td><td>${has ? meter(p.leg_current_a[j], p.current_limit_a) : "-"}</td></tr>`);
    }
    $("leg-meters").tBodies[0].innerHTML = rows.join("");
  }
  // One row per test line, one cell per axis with a target: live error (%) coloured by the
  // band it is in (the title gives target and live value in the chosen units).
  function lineErrors(f) {
    const t = f.targets, body = $("line-errors").tBodies[0];
    // live while the test runs; afterwards the last values seen during it (the DAQ goes on
    // estimating the lines at rest, where an error against the targets means nothing)
    const c = state.status && state.status.controller;
    const running = c && c.sequencer_state === "RUNNING";
    if (!running && body.rows.length && state.errorsOf === (t && t.test)) {
      $("line-bands").textContent = `alarm ±${t.alarm_pct} %, abort ±${t.abort_pct} % (${t.test}; last values during the run)`;
      return;
    }
    if (!t || !running) {  // nothing seen during a run yet
      body.innerHTML = "";
      $("line-bands").textContent = t ? `alarm ±${t.alarm_pct} %, abort ±${t.abort_pct} % (${t.test}; live while it runs)` : "";
      state.errorsOf = null;
      return;
    }
    state.errorsOf = t.test;
    const byLine = new Map();
    for (const e of f.line_errors || []) {
      if (!byLine.has(e.freq_hz)) byLine.set(e.freq_hz, {});
      byLine.get(e.freq_hz)[e.axis] = e;
    }
    body.innerHTML = [...byLine].map(([freq, cells]) => `<tr><td>${freq}</td>` + AXES.map((a, i) => {
      const e = cells[a];
      if (!e) return "<td></td>";
      const k = scale(i), err = e.error_pct;
      const band = err === null ? "none" : Math.abs(err) > t.abort_pct ? "abort" : Math.abs(err) > t.alarm_pct ? "alarm" : "ok";
      const tip = `${a} ${freq} Hz: target ${(e.target * k).toPrecision(4)}, live ${e.actual === null ? "-" : (e.actual * k).toPrecision(4)} ${unitOf(i)}; alarm ±${t.alarm_pct} %, abort ±${t.abort_pct} %`;
      return `<td class="band-${band}" title="${esc(tip)}">${err === null ? "-" : (err >= 0 ? "+" : "") + err.toFixed(2)}</td>`;
    }).join("") + "</tr>").join("");
    $("line-bands").textContent = `alarm ±${t.alarm_pct} %, abort ±${t.abort_pct} % (${t.test}, live)`;
  }

  function refresh(what) {
    if (what === "plant_info") loadRig();
    if (what === "loaded") loadLoaded();
    if (what === "frf") loadFrf();
    if (what === "results") loadResults();
    if (what === "sweep") loadSweep();
    if (what === "runs" || what === "results") loadHistory();
  }

  // --- live plots -------------------------------------------------------------------------
  function onLive(f) {
    state.live = f;
    const tp = $("time-plot"), sp = $("spectrum-plot");
    $("live-units").textContent = `(ATx, ATy, ATz in ${unitOf(0)}; ARx, ARy, ARz in ${unitOf(3)})`;
    lineErrors(f);
    if (f.time) {
      const x = f.time.t_s.map(t => t + f.time.t0_s);
      MVPlot.stack(tp, f.time.y.map((ys, i) => ({x, ys: [ys.map(v => v * scale(i))], label: label(i), colors: ["#1f4e79"]})), "time (s)");
      $("live-info").textContent = `${f.source === "dwell" ? "last dwell" : "live"}: window ${f.window_s.toFixed(3)} s ending at ${(x[x.length - 1] || 0).toFixed(2)} s`;
    } else MVPlot.stack(tp, [], "", "waiting for daq/stream");
    if (f.spectrum) {
      const logy = $("spec-log").checked;
      const t = f.targets;
      const marks = i => !t ? [] : t.lines.filter(ln => ln.target[i]).map(ln => {
        const y = ln.target[i] * scale(i), a = t.alarm_pct / 100, b = t.abort_pct / 100;
        return {x: ln.freq_hz, y, alarm: [y * (1 - a), y * (1 + a)], abort: [Math.max(y * (1 - b), y * 1e-3), y * (1 + b)]};
      });
      MVPlot.stack(sp, f.spectrum.y.map((ys, i) => ({x: f.spectrum.f_hz, ys: [ys.map(v => v * scale(i))], label: label(i), logy, colors: ["#7a1f1f"], marks: marks(i)})), "frequency (Hz)");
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
    state.rig = r;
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
    const col = legs.map(j => MVPlot.COLORS[j]), names = legs.map(j => `leg ${j + 1}`);
    const panels = [
      {x: f.freqs_hz, ys: legs.map(j => f.mag[i][j]), colors: col, names, logy: true, label: `|H| ${NAMES[i]} (SI/N)`},
      {x: f.freqs_hz, ys: legs.map(j => unwrap(f.phase_deg[i][j])), colors: col, names, label: "phase, unwrapped (°)"},
      {x: f.freqs_hz, ys: [f.cond], colors: ["#444"], names: ["cond"], logy: true, label: "condition number"},
    ];
    if (f.coherence) panels.push({x: f.freqs_hz, ys: legs.map(j => f.coherence[i][j]), colors: col, names, label: "coherence", yrange: [0, 1.05]});
    MVPlot.stack(cv, panels, "frequency (Hz)");
  }

  function unwrap(deg) {
    const out = [];
    let off = 0;
    deg.forEach((v, n) => {
      if (n) { const d = v + off - out[n - 1]; off -= 360 * Math.round(d / 360); }
      out.push(v + off);
    });
    return out;
  }

  function clearResults(r) {
    state.results = null;
    $("results-info").textContent = `run ${r.run_uid} (${r.test}): ` +
      (r.exit_status ? `ended ${r.exit_status}, no results` : "running, no results yet");
    $("results-table").tBodies[0].innerHTML = "";
  }
  async function loadResults() {
    const {data: r} = await api("/api/results");
    const body = $("results-table").tBodies[0];
    if (!r) {
      if (state.run && state.run.kind === "test") clearResults(state.run);
      else { body.innerHTML = ""; $("results-info").textContent = "no results yet"; }
      return;
    }
    state.results = r;
    $("results-info").textContent = `run ${r.run_uid} · ${r.test} · iteration ${r.iteration}${r.final ? " (final)" : ""}`;
    const conv = x => { const i = AXES.indexOf(x.axis); return i < 0 ? [1, x.unit] : [scale(i), unitOf(i)]; };
    const acc = (v, k) => v === null || v === undefined ? "-" : k === 1 ? num(v, 2) : (v * k).toPrecision(4);
    body.innerHTML = r.rows.map(x => `<tr><td class=l>${esc(x.test)}</td><td class=l>${esc(x.axis)}</td><td>${x.freq_hz}</td>
      <td>${acc(x.target, conv(x)[0])}</td><td>${acc(x.actual, conv(x)[0])}</td><td class=l>${esc(conv(x)[1])}</td><td class="error-pct">${num(x.error_pct, 2)}</td>
      <td>${num(x.offaxis_pct, 2)}</td><td class="${x.passed ? "pass" : x.status === "uncertain" ? "uncertain" : "fail"}" title="u ${num(x.uncertainty, 3)} ${esc(x.unit)}, window ${x.window_s} s">${esc(x.status.toUpperCase())}</td></tr>`).join("");
  }

  // the sweep being run: per axis, measured vs reference with the alarm and abort bands and
  // the notched reference, log frequency; the phase below (core/sweep_live.py's frame)
  async function loadSweep() {
    const {data: s} = await api("/api/sweep");
    const plot = $("sweep-plot"), sel = $("sweep-pass");
    if (!s) { $("sweep-info").textContent = "no sweep yet"; MVPlot.stack(plot, [], "", "no sweep yet"); return; }
    const have = s.axes.length ? s.axes[0].passes.map(p => p.pass) : [];
    const keep = sel.value;
    sel.innerHTML = have.map(n => `<option value="${n}">${n + 1}: ${s.passes[n].from_hz} -> ${s.passes[n].to_hz} Hz</option>`).join("");
    sel.value = have.includes(+keep) && sel.dataset.user ? keep : (have.length ? String(have[have.length - 1]) : "");
    const n = +sel.value;
    const panels = [];
    let notched = 0, points = 0;
    for (const ax of s.axes) {
      const p = ax.passes.find(q => q.pass === n);
      if (!p || !p.freq_hz.length) continue;
      points = p.freq_hz.length;
      notched = Math.max(notched, p.notched.filter(Boolean).length);
      panels.push({x: p.freq_hz, ys: [p.actual, p.reference, p.target, p.alarm[0], p.alarm[1], p.abort[0], p.abort[1]],
        names: ["measured", "reference", "notched ref.", "alarm", "alarm", "abort", "abort"],
        colors: ["#1f4e79", "#404040", "#999999", "#bf8700", "#bf8700", "#cf222e", "#cf222e"],
        label: `${ax.axis} (${ax.unit})`, logx: true, logy: true, xrange: [s.start_hz, s.end_hz],
        yrange: [0.7 * Math.min(...p.abort[0], ...p.actual), 1.4 * Math.max(...p.abort[1], ...p.actual)]});
      panels.push({x: p.freq_hz, ys: [p.phase_deg], names: ["phase"], colors: ["#1f4e79"],
        label: `${ax.axis} phase (deg)`, logx: true, xrange: [s.start_hz, s.end_hz]});
    }
    // the limit channels (leg force, response channels) beside the axes: value and limit
    const worst = [];
    for (const lc of s.limits || []) {
      const p = lc.passes.find(q => q.pass === n);
      if (!p || !p.freq_hz.length) continue;
      worst.push(`${lc.name} ${Math.max(...p.ratio).toFixed(3)}`);
      panels.push({x: p.freq_hz, ys: [p.value, p.limit], names: ["value", "limit"],
        colors: ["#6f42c1", "#cf222e"], label: `limit ${lc.name} (${lc.unit})`, logx: true, logy: true,
        xrange: [s.start_hz, s.end_hz],
        yrange: [0.7 * Math.min(...p.value, ...p.limit), 1.4 * Math.max(...p.value, ...p.limit)]});
    }
    $("sweep-info").textContent = `${s.test} (run ${s.run_uid}), ${s.passes.length} pass(es), bands ±${s.alarm_db} / ±${s.abort_db} dB` +
      (s.exit_status ? `, ended ${s.exit_status}` : ", running") + (points ? `; pass ${n + 1}: ${points} points, ${notched} notched` : "") +
      (worst.length ? `; largest value / limit: ${worst.join(", ")}` : "");
    MVPlot.stack(plot, panels, "frequency (Hz)", "waiting for the first profile points");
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

  // --- presets, profiles and the editor ------------------------------------------------------
  // The editor holds a draft; the controller holds the loaded test. Identify and Start act on
  // the loaded test only; a draft runs once it is loaded (and so validated).
  async function loadPresets() {
    const {data} = await api("/api/presets");
    state.presets = data || {};
    $("preset-group").replaceChildren(...Object.keys(state.presets).map(n => new Option(n, "preset:" + n)));
    await loadProfiles();
  }
  async function loadProfiles() {
    const {data} = await api("/api/profiles");
    state.profiles = data || {};
    $("profile-group").replaceChildren(...Object.keys(state.profiles).map(n => new Option(n, "profile:" + n)));
  }
  function chosenRows() {
    const v = $("preset").value;
    if (v.startsWith("profile:")) return state.profiles[v.slice(8)];
    return state.presets[v.startsWith("preset:") ? v.slice(7) : v];
  }
  function presetChanged() {
    const rows = chosenRows() || [];
    $("preset-row-label").hidden = rows.length <= 1;
    $("preset-row").replaceChildren(...rows.map((s, i) => new Option(`${i + 1}: ${s.name}`, i)));
  }
  function applyPreset() {
    const rows = chosenRows();
    if (!rows) return;
    MVEditor.fill(rows[+$("preset-row").value || 0]);
    $("editor-message").textContent = `${$("preset").value.replace(":", " ")} in the editor (a draft: Load it to run it)`;
    $("editor-message").className = "message";
    draftState();
  }
  const editorJson = () => JSON.stringify(MVEditor.collect());
  function draftState() {
    const d = $("draft-state");
    const clean = state.loaded && editorJson() === state.clean;
    d.textContent = !state.loaded ? "no test loaded" : clean ? "editor = loaded test" : "draft (not loaded)";
    d.className = "badge " + (clean ? "on" : "busy");
  }
  async function loadLoaded(force) {
    const {data} = await api("/api/state?station=" + STATION);
    if (!data) return;
    const spec = data.loaded_spec ? JSON.parse(data.loaded_spec) : null;
    const changed = data.loaded_spec !== state.loaded;
    const wasClean = !state.loaded || editorJson() === state.clean;
    state.loaded = data.loaded_spec || "";
    if (spec && (force || (changed && wasClean))) {
      MVEditor.fill(spec);
      state.clean = editorJson();
    } else if (spec && changed) {
      $("editor-message").textContent = `the controller now holds ${spec.name}; your draft is kept (Show loaded test to see it)`;
      $("editor-message").className = "message";
    }
    if (spec && !force && changed && !wasClean) state.clean = "\u0000";  // a draft of another test
    draftState();
  }

  function showVerdict(v, okText) {
    const unplaced = MVEditor.showIssues(v.issues || []);
    const msg = $("editor-message");
    const notes = (v.notes || []).join("\n");
    if (v.issues && v.issues.length) {
      msg.textContent = "not sent: " + v.issues.length + " problem(s)\n" +
        v.issues.map(i => `${i.field}: ${i.message}`).join("\n") + (unplaced.length ? "" : "");
      msg.className = "message error";
    } else { msg.textContent = okText + (notes ? "\n" + notes : ""); msg.className = "message ok"; }
  }

  async function validateOnly() {
    const {data} = await api("/api/validate", {spec: MVEditor.collect()});
    if (data) showVerdict(data, "valid");
  }

  async function saveProfile() {
    const {status, data} = await api("/api/profiles/save", {spec: MVEditor.collect()});
    if (!data) { $("editor-message").textContent = `save: HTTP ${status}`; return; }
    if (!data.ok) { showVerdict(data, ""); return; }
    await loadProfiles();
    $("editor-message").textContent = `profile ${data.name} saved (${data.path})`;
    $("editor-message").className = "message ok";
  }
  async function downloadProfile() {
    const r = await fetch("/api/profiles/toml", {method: "POST", body: JSON.stringify({spec: MVEditor.collect()}),
      headers: {"Content-Type": "application/json", "X-Microvib-Station": STATION}});
    if (!r.ok) { const d = await r.json(); showVerdict(d, ""); return; }
    const a = document.createElement("a");
    a.href = URL.createObjectURL(new Blob([await r.text()], {type: "application/toml"}));
    a.download = (MVEditor.collect().name || "test") + ".toml";
    a.click();
  }
  async function uploadProfile(ev) {
    const file = ev.target.files[0];
    if (!file) return;
    const {data} = await api("/api/profiles/upload", {toml: await file.text()});
    if (!data || !data.ok) { showVerdict(data || {issues: [{field: "file", message: "upload failed"}]}, ""); return; }
    MVEditor.fill(data.specs[0]);
    $("editor-message").textContent = `${file.name}: ${data.specs.length} test(s); the first is in the editor (a draft: Load it to run it)`;
    $("editor-message").className = "message";
    draftState();
  }

  async function takeControl() {
    const {data} = await api("/api/control/take", {});
    $("cmd-message").textContent = data && data.ok ? "this station has control" : "take control failed";
  }

  async function command(name) {
    const body = {};
    if (name === "load") body.spec = MVEditor.collect();
    if (name === "identify") body.method = $("ident-method").value || (state.loaded ? JSON.parse(state.loaded).identification?.method : "") || "stepped";
    if (name === "start") {
      const it = $("start-iterations").value.trim();
      if (it !== "") body.iterations = /^\d+$/.test(it) ? +it : it;
    }
    const out = $("cmd-message");
    const onLoaded = ["identify", "start"].includes(name) && state.loaded ? ` ${JSON.parse(state.loaded).name}` : "";
    const draftNote = onLoaded && editorJson() !== state.clean ? " (the loaded test; the editor's draft is not loaded)" : "";
    out.textContent = name + onLoaded + " …"; out.className = "message";
    const {status, data} = await api("/api/cmd/" + name, body);
    if (!data) { out.textContent = `${name}: HTTP ${status}`; out.className = "message error"; return; }
    const failed = (data.steps || []).find(s => !s.ok);
    if (failed && failed.cmd === "load_test" && !data.error) data.error = failed.error;
    if (data.issues) { showVerdict(data, ""); out.textContent = `${name}: not sent (invalid test)`; out.className = "message error"; return; }
    MVEditor.clearIssues();
    if (data.ok) {
      const fill = (data.frf_fill || (data.steps || []).map(s => (s.data || {}).frf_fill).find(Boolean) || []).filter(n => n.method !== "measured");
      out.textContent = `${name}: ok` + draftNote + (fill.length ? `\nFRF not measured at ${fill.map(n => (+n.freq_hz).toFixed(3) + " Hz (" + n.method + ")").join(", ")}: Identify first to measure them` : "");
      out.className = "message ok";
      if (fill.length && name === "load") {  // the offer: identify on the test's own lines
        const b = document.createElement("button");
        b.id = "btn-identify-first"; b.textContent = "Identify now";
        b.addEventListener("click", () => command("identify"));
        out.append(" ", b);
      }
      $("editor-message").textContent = (data.notes || []).join("\n");
      if (name === "load") { state.loaded = JSON.stringify(body.spec); await loadLoaded(true); }
    } else {
      out.textContent = `${name} refused: ${data.error}${data.field ? " [" + data.field + "]" : ""}`;
      out.className = "message error";
      if (data.field && data.field.startsWith("spec.")) MVEditor.showIssues([{field: data.field.replace(/^spec\./, ""), message: "controller: " + data.error}]);
    }
  }

  function init() {
    MVEditor.init();
    const out = ["x", "y", "z", "rx", "ry", "rz"];
    out.forEach((a, i) => $("frf-out").append(new Option(a, i)));
    [1, 2, 3, 4, 5, 6].forEach(j => $("frf-leg").append(new Option("leg " + j, j - 1)));
    $("frf-out").addEventListener("change", drawFrf);
    $("frf-leg").addEventListener("change", drawFrf);
    $("sweep-pass").addEventListener("change", () => { $("sweep-pass").dataset.user = "1"; loadSweep(); });
    $("window").addEventListener("change", sendWindow);
    $("hold").addEventListener("change", sendWindow);
    $("preset").addEventListener("change", presetChanged);
    $("btn-apply-preset").addEventListener("click", applyPreset);
    $("btn-validate").addEventListener("click", validateOnly);
    $("btn-revert").addEventListener("click", () => loadLoaded(true));
    $("btn-save-profile").addEventListener("click", saveProfile);
    $("btn-download-profile").addEventListener("click", downloadProfile);
    $("profile-upload").addEventListener("change", uploadProfile);
    $("btn-take").addEventListener("click", takeControl);
    $("panel-editor").addEventListener("input", draftState);
    $("panel-editor").addEventListener("change", draftState);
    for (const id of ["units-trans", "units-rot"]) $(id).addEventListener("change", () => {
      localStorage.setItem("mv-" + id, $(id).value);
      if (state.live) onLive(state.live);
      loadResults();
    });
    for (const id of ["units-trans", "units-rot"]) { const v = localStorage.getItem("mv-" + id); if (v) $(id).value = v; }
    document.querySelectorAll("button[data-cmd]").forEach(b => {
      b.disabled = true;
      b.addEventListener("click", () => command(b.dataset.cmd));
    });
    MVPlot.stack($("time-plot"), [], "", "waiting for daq/stream");
    MVPlot.stack($("spectrum-plot"), [], "", "waiting for daq/spectrum");
    drawFrf();
    loadPresets();
    loadRig(); loadFrf(); loadResults(); loadHistory(); loadEvents();
    loadLoaded(true).then(connect);
  }
  init();
})();
