// pneumpc dashboard (SPEC 18): runs, run, compare, study and live pages over the JSON API.
// Data arrive in SI; they are converted for display here (mm, bar, J, ms), the edge of the system.
"use strict";

const main = document.getElementById("main");
const COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf"];
window.__plots = {};          // plot name -> uPlot (read by the browser tests)
let liveSource = null;        // the EventSource of the live page, closed when leaving it

const api = async (path, opts) => {
  const r = await fetch(path, opts);
  const body = await r.json();
  if (!r.ok) throw new Error(body.error || body.message || r.statusText);
  return body;
};
const esc = (s) => String(s ?? "").replace(/[&<>"']/g, (c) => ({"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;"}[c]));
const fmt = (v, d = 2) => (v === null || v === undefined || Number.isNaN(v)) ? "" : Number(v).toFixed(d);
const scale = (arr, k, off = 0) => arr ? arr.map((v) => v === null ? null : (v - off) * k) : null;

// ---------------------------------------------------------------- plots (uPlot)
function plot(el, name, title, xLabel, yLabel, series, data, extra = {}) {
  const div = document.createElement("div");
  div.className = "plot";
  div.dataset.plot = name;
  el.appendChild(div);
  const width = Math.max(480, Math.min(900, div.clientWidth - 10 || 560));
  const opts = {
    title, width, height: 230,
    scales: {x: {time: false}},
    series: [{label: xLabel}, ...series.map((s, i) => ({
      stroke: s.color || COLORS[i % COLORS.length], width: 1.3, spanGaps: true, ...s}))],
    axes: [{label: xLabel}, {label: yLabel, size: 60}],
    ...extra,
  };
  const u = new uPlot(opts, data, div);
  window.__plots[name] = u;
  return u;
}
const stepped = () => uPlot.paths.stepped({align: 1});

// the plots of one run's (or the live run's) columns; returns {name: [uPlot, builder]}
function runPlots(el, c, prefix = "", circuit = null) {
  const t = c.t_s || [];
  const out = {};
  const add = (name, title, yl, series, cols) => {
    if (!cols.some((a) => a && a.some((v) => v !== null)) && !(circuit && (name === "pumps" || name === "tank"))) return;
    out[name] = plot(el, prefix + name, title, "t [s]", yl, series, [t, ...cols.map((a) => a || t.map(() => null))]);
  };
  const y = scale(c.y_m, 1e3), yd = scale(c.yd_m, 1e3);
  add("position", "Position and setpoint", "[mm]", [{label: "y"}, {label: "setpoint", dash: [6, 4], color: "#555"}], [y, yd]);
  const err = y && yd ? y.map((v, i) => v === null || yd[i] === null ? null : yd[i] - v) : null;
  add("error", "Tracking error (setpoint - y)", "[mm]", [{label: "error"}], [err]);
  add("pressures", "Chamber pressures (absolute)", "[bar]", [{label: "pa"}, {label: "pb"}], [scale(c.pa_Pa, 1e-5), scale(c.pb_Pa, 1e-5)]);
  add("mode", "Valve mode", "[-]", [{label: "mode", paths: stepped()}], [c.mode]);
  const hasSpeed = circuit ? circuit === "DPC" : ["n_a_rpm", "n_b_rpm"].some((k) => c[k] && c[k].some((v) => v));
  if (hasSpeed) add("pumps", "Pump speeds", "[rpm]", [{label: "n_a"}, {label: "n_b"}], [c.n_a_rpm, c.n_b_rpm]);
  if (circuit !== "DPC") add("tank", "Tank pressure (absolute)", "[bar]", [{label: "pt"}], [scale(c.pt_Pa, 1e-5)]);
  add("energy", "Cumulative energy", "[J]", [{label: "system"}, {label: "pump"}, {label: "valve"}], [c.e_system_J, c.e_pump_J, c.e_valve_J]);
  add("timing", "Loop timing", "[ms]", [{label: "period"}, {label: "compute"}, {label: "I/O"}], [c.period_ms, c.compute_ms, c.io_ms]);
  return out;
}

// ---------------------------------------------------------------- runs page
async function pageRuns() {
  const {runs} = await api("/api/runs");
  main.innerHTML = `<h2>Runs, reproductions and studies</h2>
    <div class="toolbar"><input id="filter" placeholder="filter (any column)" size="40">
    <button id="compare-btn" disabled>Compare selected</button> <span id="count"></span></div>
    <table id="runs-table"><thead><tr><th></th><th>name</th><th>kind</th><th>group</th><th>experiment</th>
    <th>circuit</th><th>status</th><th>RMSE [mm]</th><th>MSSE [mm]</th><th>energy [J]</th><th>stalled</th></tr></thead>
    <tbody>${runs.map((r) => `<tr data-name="${esc(r.name)}" data-kind="${r.kind}">
      <td>${r.kind === "run" ? `<input type="checkbox" class="pick" value="${esc(r.name)}">` : ""}</td>
      <td><a href="#/${r.kind === "study" ? "study" : "run"}/${encodeURI(r.name)}">${esc(r.name)}</a></td>
      <td>${r.kind}${r.rig ? " (rig)" : ""}</td><td>${esc(r.group)}</td><td>${esc(r.experiment)}</td>
      <td>${esc(r.circuit)}</td><td class="status-${esc(r.status)}">${esc(r.status)}</td>
      <td class="num">${fmt(r.rmse_mm, 3)}</td><td class="num">${fmt(r.msse_mm, 3)}</td>
      <td class="num">${fmt(r.energy_J, 1)}</td><td>${r.stalled ? "yes" : ""}</td></tr>`).join("")}</tbody></table>`;
  const rows = [...main.querySelectorAll("#runs-table tbody tr")];
  const count = () => {
    document.getElementById("count").textContent =
      `${rows.filter((r) => !r.classList.contains("hidden")).length} of ${rows.length} shown`;
  };
  document.getElementById("filter").addEventListener("input", (ev) => {
    const q = ev.target.value.toLowerCase();
    rows.forEach((r) => r.classList.toggle("hidden", q && !r.textContent.toLowerCase().includes(q)));
    count();
  });
  const btn = document.getElementById("compare-btn");
  const picked = () => [...main.querySelectorAll(".pick:checked")].map((c) => c.value);
  main.querySelectorAll(".pick").forEach((c) => c.addEventListener("change", () => { btn.disabled = picked().length < 2; }));
  btn.addEventListener("click", () => { location.hash = "#/compare?runs=" + picked().map(encodeURIComponent).join(","); });
  count();
}

// ---------------------------------------------------------------- a run's page
const KEY_METRICS = [["rmse_mm", "RMSE [mm]"], ["mae_mm", "MAE [mm]"], ["msse_mm", "MSSE [mm]"],
  ["mos_mm", "overshoot [mm]"], ["start_time_s", "start time [s]"], ["settling_time_s", "settling time [s]"],
  ["mode_switches", "mode switches"], ["stalled", "stalled"], ["init_energy_J", "pre-charge energy [J]"]];

function metricsTable(ms, names) {
  const get = (m, k) => (m ? m[k] : undefined);
  const rows = KEY_METRICS.map(([k, label]) => [label, ms.map((m) => get(m, k))]);
  rows.push(["energy, system [J]", ms.map((m) => m && m.energy_J ? m.energy_J.system : null)]);
  rows.push(["energy, pump [J]", ms.map((m) => m && m.energy_J ? m.energy_J.pump : null)]);
  rows.push(["energy, valve [J]", ms.map((m) => m && m.energy_J ? m.energy_J.valve : null)]);
  rows.push(["solve time p99 [ms]", ms.map((m) => m && m.solve_time_ms ? m.solve_time_ms.p99 : null)]);
  if (ms.some((m) => m && m.loop)) {
    rows.push(["loop overruns", ms.map((m) => m && m.loop ? m.loop.overruns : null)]);
    rows.push(["loop overrun fraction", ms.map((m) => m && m.loop ? m.loop.overrun_fraction : null)]);
  }
  const cell = (v) => typeof v === "number" ? `<td class="num">${fmt(v, 4)}</td>` : `<td>${esc(v === true ? "yes" : v === false ? "no" : v)}</td>`;
  return `<table class="metrics"><thead><tr><th>metric</th>${names.map((n) => `<th>${esc(n)}</th>`).join("")}</tr></thead>
    <tbody>${rows.map(([l, vs]) => `<tr><td>${l}</td>${vs.map(cell).join("")}</tr>`).join("")}</tbody></table>`;
}

async function pageRun(name) {
  const r = await api("/api/runs/" + encodeURI(name));
  const st = (r.metrics && r.metrics.status) || (r.status && r.status.status) || "unknown";
  main.innerHTML = `<h2>${esc(name)} <small class="status-${esc(st)}">${esc(st)}</small></h2>
    <p>${esc(r.path)} &middot; ${r.series.samples} samples${r.series.stride > 1 ? `, every ${r.series.stride}th shown` : ""}</p>
    ${r.metrics ? metricsTable([r.metrics], ["value"]) : "<p>no metrics.json yet</p>"}
    <h3>Figures</h3><div class="plots" id="plots"></div>
    <details><summary>metrics.json</summary><pre>${esc(JSON.stringify(r.metrics, null, 1))}</pre></details>`;
  if (!r.series.samples) document.getElementById("plots").innerHTML = "<p>no time series kept for this run</p>";
  else runPlots(document.getElementById("plots"), r.series.columns);
}

// ---------------------------------------------------------------- compare
async function pageCompare(query) {
  const names = (new URLSearchParams(query).get("runs") || "").split(",").filter(Boolean);
  if (names.length < 1) {
    main.innerHTML = `<h2>Compare</h2><p>Tick two or more runs on the <a href="#/runs">Runs</a> page, then "Compare selected".</p>`;
    return;
  }
  const runs = await Promise.all(names.map((n) => api("/api/runs/" + encodeURI(n))));
  main.innerHTML = `<h2>Compare ${names.length} runs</h2>${metricsTable(runs.map((r) => r.metrics), names)}
    <div class="plots" id="plots"></div>`;
  const el = document.getElementById("plots");
  const tables = runs.map((r) => r.series.columns);
  const overlay = (pname, title, yl, pick) => {
    const parts = tables.map((c) => [c.t_s || [], pick(c) || (c.t_s || []).map(() => null)]);
    const joined = uPlot.join(parts);
    plot(el, pname, title, "t [s]", yl, names.map((n) => ({label: n})), joined);
  };
  const sp = tables[0];
  overlay("cmp-position", "Position (setpoint of the first run dashed)", "[mm]", (c) => scale(c.y_m, 1e3));
  const spData = uPlot.join([[sp.t_s || [], scale(sp.yd_m, 1e3) || []]]);
  window.__plots["cmp-position"].addSeries({label: "setpoint (" + names[0] + ")", stroke: "#555", dash: [6, 4], spanGaps: true});
  const u = window.__plots["cmp-position"];
  const tx = u.data[0], map = new Map(spData[0].map((t, i) => [t, spData[1][i]]));
  u.setData([...u.data, tx.map((t) => map.has(t) ? map.get(t) : null)]);
  overlay("cmp-error", "Tracking error", "[mm]", (c) => c.y_m && c.yd_m ? c.y_m.map((v, i) => v === null || c.yd_m[i] === null ? null : (c.yd_m[i] - v) * 1e3) : null);
  overlay("cmp-energy", "Cumulative system energy", "[J]", (c) => c.e_system_J);
  overlay("cmp-pa", "Pressure pa (absolute)", "[bar]", (c) => scale(c.pa_Pa, 1e-5));
}

// ---------------------------------------------------------------- study
function scatter(el, name, title, xs, ys, xl, yl, rows, onclick, pareto) {
  const W = 520, H = 300, L = 60, B = 40;
  const num = xs.every((v) => typeof v === "number" || v === null);
  const cats = num ? null : [...new Set(xs.map(String))];
  const xv = num ? xs : xs.map((v) => cats.indexOf(String(v)));
  const ok = xv.map((x, i) => x !== null && ys[i] !== null);
  const fx = xv.filter((_, i) => ok[i]), fy = ys.filter((_, i) => ok[i]);
  const [x0, x1] = [Math.min(...fx), Math.max(...fx)], [y0, y1] = [Math.min(...fy), Math.max(...fy)];
  const sx = (x) => L + (x1 > x0 ? (x - x0) / (x1 - x0) : 0.5) * (W - L - 10);
  const sy = (y) => H - B - (y1 > y0 ? (y - y0) / (y1 - y0) : 0.5) * (H - B - 20);
  let s = `<div class="plot" data-plot="${esc(name)}"><b>${esc(title)}</b><br><svg width="${W}" height="${H}">`;
  s += `<line x1="${L}" y1="${H - B}" x2="${W}" y2="${H - B}" stroke="#999"/><line x1="${L}" y1="10" x2="${L}" y2="${H - B}" stroke="#999"/>`;
  s += `<text x="${(W + L) / 2}" y="${H - 8}" text-anchor="middle">${esc(xl)}</text>`;
  s += `<text x="12" y="${H / 2}" transform="rotate(-90 12 ${H / 2})" text-anchor="middle">${esc(yl)}</text>`;
  if (fx.length) {
    s += `<text x="${L}" y="${H - B + 14}">${num ? fmt(x0, 3) : esc(cats[0])}</text><text x="${W - 10}" y="${H - B + 14}" text-anchor="end">${num ? fmt(x1, 3) : esc(cats[cats.length - 1])}</text>`;
    s += `<text x="${L - 4}" y="${H - B}" text-anchor="end">${fmt(y0, 3)}</text><text x="${L - 4}" y="16" text-anchor="end">${fmt(y1, 3)}</text>`;
  }
  xv.forEach((x, i) => {
    if (!ok[i]) return;
    s += `<circle class="pt${pareto && rows[i].pareto ? " pareto" : ""}" data-i="${i}" cx="${sx(x)}" cy="${sy(ys[i])}" r="4"><title>${esc(JSON.stringify(rows[i]))}</title></circle>`;
  });
  s += "</svg></div>";
  el.insertAdjacentHTML("beforeend", s);
  el.lastElementChild.querySelectorAll("circle").forEach((c) => c.addEventListener("click", () => onclick(rows[+c.dataset.i])));
}

async function pageStudy(name) {
  const s = await api("/api/studies/" + encodeURI(name));
  const rows = s.rows;
  const open = (r) => { if (r.run_folder) location.hash = "#/run/" + encodeURI(name + "/" + r.run_folder); };
  main.innerHTML = `<h2>Study ${esc(name)} <small>${esc(s.study.status || "")}</small></h2>
    <p>${rows.length} runs, keys: ${s.keys.map(esc).join(", ") || "none"}. Click a point to open its run
    (the Pareto front over RMSE and system energy in red).</p><div class="plots" id="plots"></div>`;
  const el = document.getElementById("plots");
  if (s.objectives.length === 2)
    scatter(el, "pareto", "Pareto front: RMSE vs system energy", rows.map((r) => r.energy_system_J), rows.map((r) => r.rmse_mm),
      "system energy [J]", "RMSE [mm]", rows, open, true);
  for (const k of s.keys) {
    scatter(el, "effect-" + k, `Effect of ${k} on RMSE`, rows.map((r) => r[k] ?? null), rows.map((r) => r.rmse_mm), k, "RMSE [mm]", rows, open, true);
    if (rows.some((r) => r.energy_system_J !== null && r.energy_system_J !== undefined))
      scatter(el, "effect-energy-" + k, `Effect of ${k} on energy`, rows.map((r) => r[k] ?? null), rows.map((r) => r.energy_system_J), k, "system energy [J]", rows, open, true);
  }
}

// ---------------------------------------------------------------- live
const LIVE_WINDOW = 2000;     // samples shown (20 s at Ts = 10 ms)
const LIVE_COLS = ["t_s", "yd_m", "y_m", "pa_Pa", "pb_Pa", "pt_Pa", "n_a_rpm", "n_b_rpm", "mode", "e_system_J", "period_ms", "compute_ms", "io_ms"];

async function pageLive() {
  const info = await api("/api/info");
  if (!info.live) {
    main.innerHTML = `<h2>Live</h2><p id="no-live">No live run on this dashboard. Start one with
      <code>pneumpc rig run EXPERIMENT --io sim --live</code>; it serves this page.</p>`;
    return;
  }
  main.innerHTML = `<h2>Live run <span id="live-name"></span></h2>
    <div id="live-end"></div>
    <div class="panel">
      <div><b>samples</b><span id="live-samples">0</span></div>
      <div><b>updates / s</b><span id="live-rate">-</span></div>
      <div><b>lag behind the loop [ms]</b><span id="live-lag">-</span></div>
      <div><b>loop period [ms]</b><span id="live-period">-</span></div>
      <div><b>overruns</b><span id="live-overruns">0</span></div>
      <div><b>fallbacks</b><span id="live-fallbacks">0</span></div>
      ${info.allow_stop ? `<div id="stop-box"><b>stop the run (outputs off)</b>
        <input id="stop-token" placeholder="token printed at start" size="26">
        <button id="stop-btn" class="stop">Stop run</button> <span id="stop-msg"></span></div>` : ""}
    </div>
    <ul id="alarms"></ul><div class="plots" id="plots"></div>`;
  if (info.allow_stop) {
    document.getElementById("stop-btn").addEventListener("click", async () => {
      const r = await fetch("/api/stop", {method: "POST", headers: {"X-Pneumpc-Token": document.getElementById("stop-token").value}});
      document.getElementById("stop-msg").textContent = `${r.status}: ${(await r.json()).message}`;
    });
  }
  const cols = Object.fromEntries(LIVE_COLS.map((k) => [k, []]));
  let plots = null, overruns = 0, fallbacks = 0, updates = 0, circuit = null, first = true;
  const lags = [], stamps = [];
  window.__live = {samples: 0, updates: 0, lagMs: null, maxLagMs: null};
  liveSource = new EventSource("/api/live");
  liveSource.onmessage = (ev) => {
    const msg = JSON.parse(ev.data);
    const now = Date.now() / 1000;
    if (msg.info) {
      document.getElementById("live-name").textContent = `${msg.info.experiment || ""} (${msg.info.circuit || ""}, ${msg.info.io || ""})`;
      circuit = msg.info.circuit || null;
    }
    if (msg.alarms) {
      document.getElementById("alarms").innerHTML = msg.alarms.map((a) => `<li>t = ${fmt(a.t_s, 2)} s: ${esc(a.kind)} ${esc(a.message)}</li>`).join("");
    }
    if (msg.end) {
      document.getElementById("live-end").innerHTML = `<p class="ended" id="ended">Run ended: <b>${esc(msg.end.status)}</b> ${esc(msg.end.reason || "")}</p>`;
    }
    for (const s of msg.samples) {
      for (const k of LIVE_COLS) cols[k].push(s[k]);
      if (s.overrun) overruns++;
      if (s.fallback) fallbacks++;
      if (!first) lags.push((now - s.wall_s) * 1e3);     // the first batch is history, not lag
    }
    if (msg.samples.length) {
      updates++;
      stamps.push(performance.now());
      while (stamps.length && stamps[0] < stamps[stamps.length - 1] - 2000) stamps.shift();
      for (const k of LIVE_COLS) if (cols[k].length > LIVE_WINDOW) cols[k].splice(0, cols[k].length - LIVE_WINDOW);
      if (lags.length > 500) lags.splice(0, lags.length - 500);
      const last = msg.samples[msg.samples.length - 1];
      const lag = (now - last.wall_s) * 1e3;
      window.__live = {samples: (window.__live.samples || 0) + msg.samples.length, updates,
        lagMs: first ? null : lag, maxLagMs: lags.length ? Math.max(...lags) : null};
      document.getElementById("live-samples").textContent = window.__live.samples;
      if (stamps.length > 1) document.getElementById("live-rate").textContent =
        fmt((stamps.length - 1) / ((stamps[stamps.length - 1] - stamps[0]) / 1000), 1);
      if (lags.length) document.getElementById("live-lag").textContent =
        `${fmt(lag, 0)} (max ${fmt(Math.max(...lags), 0)} over the last ${lags.length} samples)`;
      first = false;
      document.getElementById("live-period").textContent = fmt(last.period_ms, 2);
      document.getElementById("live-overruns").textContent = overruns;
      document.getElementById("live-fallbacks").textContent = fallbacks;
      if (!plots) {
        plots = runPlots(document.getElementById("plots"), cols, "live-", circuit);
      } else {
        const c = cols, y = scale(c.y_m, 1e3), yd = scale(c.yd_m, 1e3);
        const data = {
          position: [y, yd], error: [y.map((v, i) => v === null || yd[i] === null ? null : yd[i] - v)],
          pressures: [scale(c.pa_Pa, 1e-5), scale(c.pb_Pa, 1e-5)], mode: [c.mode], pumps: [c.n_a_rpm.slice(), c.n_b_rpm.slice()],
          tank: [scale(c.pt_Pa, 1e-5)], energy: [c.e_system_J, c.e_system_J.map(() => null), c.e_system_J.map(() => null)],
          timing: [c.period_ms, c.compute_ms, c.io_ms],
        };
        for (const [k, u] of Object.entries(plots)) u.setData([c.t_s.slice(), ...data[k]]);
      }
    }
  };
}

// ---------------------------------------------------------------- router
async function route() {
  if (liveSource) { liveSource.close(); liveSource = null; }
  window.__plots = {};
  const h = location.hash.replace(/^#\/?/, "") || "runs";
  const [path, query] = h.split("?");
  const [page, ...rest] = path.split("/");
  const name = decodeURI(rest.join("/"));
  document.querySelectorAll("header nav a").forEach((a) => a.classList.toggle("active", a.id === "nav-" + page));
  try {
    if (page === "run") await pageRun(name);
    else if (page === "compare") await pageCompare(query || "");
    else if (page === "study") await pageStudy(name);
    else if (page === "live") await pageLive();
    else await pageRuns();
  } catch (e) {
    main.innerHTML = `<p class="status-failed" id="error">${esc(e.message)}</p>`;
  }
  document.body.dataset.page = page;
}
window.addEventListener("hashchange", route);
api("/api/info").then((i) => { document.getElementById("version").textContent = `pneumpc ${i.version}`; }).catch(() => {});
route();
