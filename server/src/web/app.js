// The lab engineer's page: plain DOM, the same HTTP API as every client, the
// bearer token kept in sessionStorage (gone when the tab closes). Figures
// and the report need the token too, so they are fetched and shown through
// blob URLs / a sandboxed iframe rather than linked.

const $ = (sel) => document.querySelector(sel);
const state = { token: sessionStorage.getItem("stickslip-token") || "", rig: null, rigs: [], uploads: [], file: null };

function say(text, bad = false) {
  const s = $("#status");
  s.textContent = text;
  s.classList.toggle("bad", bad);
}

class ApiProblem extends Error {
  constructor(problem) {
    super(problem.detail || problem.title || "request failed");
    this.problem = problem;
  }
}

async function api(path, options = {}) {
  const headers = new Headers(options.headers || {});
  headers.set("Authorization", `Bearer ${state.token}`);
  const resp = await fetch(path, { ...options, headers });
  if (!resp.ok) {
    let problem = { status: resp.status, title: resp.statusText, detail: `${resp.status} ${resp.statusText}` };
    if ((resp.headers.get("content-type") || "").includes("json")) problem = await resp.json();
    throw new ApiProblem(problem);
  }
  return resp;
}
const getJson = async (path) => (await api(path)).json();

// ---- errors, at the row and column the problem names -------------------

function showProblem(box, err, csvText) {
  box.replaceChildren();
  if (!err) return;
  const p = err.problem || { detail: String(err) };
  const head = document.createElement("p");
  head.className = "bad";
  head.setAttribute("role", "alert");
  const errors = p.errors || [];
  // With a list of errors the detail only repeats the first of them.
  head.textContent = errors.length
    ? `Not accepted: ${errors.length} problem${errors.length === 1 ? "" : "s"} in the file.`
    : p.detail || p.title;
  box.append(head);
  if (errors.length) {
    const ul = document.createElement("ul");
    for (const e of errors) {
      const li = document.createElement("li");
      const where = [e.line ? `line ${e.line}` : null, e.column ? `column “${e.column}”` : null].filter(Boolean).join(", ");
      li.textContent = where ? `${where}: ${e.message}` : e.message;
      ul.append(li);
    }
    box.append(ul);
  }
  if (csvText && errors.some((e) => e.line)) box.append(csvExcerpt(csvText, errors));
}

// The offending lines of the CSV with the named cell marked, so the
// operator sees the value at fault, not only its coordinates.
function csvExcerpt(text, errors) {
  const lines = text.split(/\r?\n/);
  const header = (lines[0] || "").split(",").map((h) => h.trim());
  const table = document.createElement("table");
  table.className = "csv-excerpt";
  const cap = document.createElement("caption");
  cap.textContent = "Where in the file";
  table.append(cap);
  const thead = table.createTHead().insertRow();
  thead.append(Object.assign(document.createElement("th"), { textContent: "line", scope: "col" }));
  for (const h of header) thead.append(Object.assign(document.createElement("th"), { textContent: h, scope: "col" }));
  const body = table.createTBody();
  const shown = [...new Set(errors.filter((e) => e.line).map((e) => e.line))].sort((a, b) => a - b).slice(0, 10);
  for (const n of shown) {
    const row = body.insertRow();
    row.className = "at-fault";
    row.append(Object.assign(document.createElement("th"), { textContent: String(n), scope: "row" }));
    const cells = (lines[n - 1] || "").split(",");
    const bad = errors.filter((e) => e.line === n).map((e) => e.column);
    header.forEach((h, i) => {
      const td = row.insertCell();
      td.textContent = cells[i] ?? "";
      if (bad.includes(h)) {
        td.className = "cell-at-fault";
        td.title = errors.find((e) => e.line === n && e.column === h).message;
      }
    });
  }
  return table;
}

// ---- token ------------------------------------------------------------------

async function useToken(token) {
  state.token = token;
  try {
    await loadRigs();
    sessionStorage.setItem("stickslip-token", token);
    $("#app").hidden = false;
    $("#forget").hidden = false;
    $("#token").value = "";
    $("#token").placeholder = "token in use (paste another to switch)";
    say(`Signed in: ${state.rigs.length} rig${state.rigs.length === 1 ? "" : "s"}.`);
  } catch (e) {
    $("#app").hidden = true;
    say(e.problem && e.problem.status === 401 ? "That token is not valid." : `Cannot reach the service: ${e.message}`, true);
  }
}

// ---- rigs ---------------------------------------------------------------------

async function loadRigs() {
  const list = await getJson("/v1/rigs");
  state.rigs = list.rigs;
  const ul = $("#rig-list");
  ul.replaceChildren();
  for (const r of list.rigs) {
    const li = document.createElement("li");
    const b = document.createElement("button");
    b.type = "button";
    b.textContent = r.name;
    b.dataset.rig = r.id;
    b.setAttribute("aria-current", state.rig && state.rig.id === r.id ? "true" : "false");
    b.addEventListener("click", () => openRig(r.id));
    li.append(b);
    ul.append(li);
  }
  $("#new-rig").open = list.rigs.length === 0;
}

async function createRig(form) {
  const f = new FormData(form);
  const num = (k) => (f.get(k) === "" ? undefined : Number(f.get(k)));
  const law = f.get("law");
  const body = {
    name: f.get("name"),
    mass_kg: num("mass_kg"),
    controller: {
      law, implementation: "sampled", kp: num("kp"), kd: num("kd"), rate_hz: num("rate_hz"),
      position_filter_samples: 0, derivative_filter_samples: 0, force_limit_n: num("force_limit_n"),
      ...(law === "pid" ? { ki: num("ki") } : {}),
    },
    quantization: { position_m: num("position_m"), force_n: num("force_n"), force_rounding: f.get("force_rounding") },
  };
  const box = form.querySelector("[data-errors]");
  try {
    const rig = await (await api("/v1/rigs", { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) })).json();
    showProblem(box, null);
    await loadRigs();
    await openRig(rig.id);
    say(`Rig “${rig.name}” created.`);
  } catch (e) {
    showProblem(box, e);
  }
}

async function openRig(id) {
  const rig = await getJson(`/v1/rigs/${encodeURIComponent(id)}`);
  state.rig = rig;
  for (const b of document.querySelectorAll("#rig-list button")) b.setAttribute("aria-current", b.dataset.rig === id ? "true" : "false");
  $("#no-rig").hidden = true;
  $("#rig-view").hidden = false;
  $("#rig-name").textContent = rig.name;
  const c = rig.controller;
  $("#rig-meta").textContent = `${rig.mass_kg} kg · ${c.law.toUpperCase()} ${c.implementation}, Kp ${c.kp}, Kd ${c.kd}${c.ki !== undefined ? `, Ki ${c.ki}` : ""}${c.rate_hz ? `, ${c.rate_hz} Hz` : ""} · created ${new Date(rig.created_at).toLocaleString()}`;
  $("#live").hidden = true;
  await Promise.all([loadUploads(), loadModels()]);
}

// ---- uploads -----------------------------------------------------------------

const kindName = { sticking_limits: "sticking limits", trace: "trace" };

async function loadUploads() {
  const list = await getJson(`/v1/rigs/${state.rig.id}/uploads`);
  state.uploads = list.uploads;
  const tb = $("#upload-list");
  tb.replaceChildren();
  for (const u of [...list.uploads].reverse()) {
    const tr = tb.insertRow();
    tr.insertCell().textContent = new Date(u.created_at).toLocaleString();
    tr.insertCell().textContent = kindName[u.kind] || u.kind;
    tr.insertCell().textContent = `${(u.bytes / 1024).toFixed(1)} KiB`;
    const st = tr.insertCell();
    st.textContent = u.rejected ? "rejected" : "ok";
    st.className = u.rejected ? "bad" : "ok";
    const act = tr.insertCell();
    if (u.kind === "sticking_limits" && !u.rejected) {
      const b = document.createElement("button");
      b.type = "button";
      b.textContent = "Show levels";
      b.addEventListener("click", () => showLimits(u.id));
      act.append(b);
    }
  }
  if (!list.uploads.length) {
    const td = tb.insertRow().insertCell();
    td.colSpan = 5;
    td.className = "empty";
    td.textContent = "Nothing uploaded yet.";
  }
  const fill = (sel, kind, keep) => {
    const s = $(sel);
    const prev = s.value;
    s.querySelectorAll("option[data-upload]").forEach((o) => o.remove());
    for (const u of [...list.uploads].reverse().filter((u) => u.kind === kind && !u.rejected)) {
      const when = new Date(u.created_at).toLocaleString([], { dateStyle: "short", timeStyle: "medium" });
      const o = new Option(`${when} · ${u.id.slice(0, 8)}`, u.id);
      o.dataset.upload = "1";
      s.append(o);
    }
    if (keep && prev) s.value = prev;
    const none = s.querySelector("option[data-none]");
    if (none) none.hidden = s.options.length > 1;
    if (none && s.options.length > 1 && s.value === "") s.selectedIndex = 1;
  };
  fill("#fit-trace", "trace", true);
  fill("#fit-limits", "sticking_limits", true);
}

async function svgBlobUrl(path) {
  const text = await (await api(path)).text();
  return URL.createObjectURL(new Blob([text], { type: "image/svg+xml" }));
}

async function showLimits(id) {
  const fig = $("#limits-figure");
  const img = $("#limits-img");
  img.src = await svgBlobUrl(`/v1/rigs/${state.rig.id}/sticking-limits/${id}/plot.svg`);
  img.alt = "Static friction levels per gain, with mean, bound, trend and outliers";
  $("#limits-caption").textContent = `Sticking limits ${id.slice(0, 8)}: Fs+ and Fs− per row.`;
  fig.hidden = false;
}

function setFile(file) {
  state.file = file;
  $("#file-name").textContent = file ? `${file.name} (${(file.size / 1024).toFixed(1)} KiB)` : "";
  $("#upload-btn").disabled = !file;
  if (file) {
    // The kind from the header line: kp,... is a sticking-limits table, t,... a trace.
    file.slice(0, 200).text().then((head) => {
      const cols = head.split(/\r?\n/)[0].split(",").map((c) => c.trim());
      const kind = cols.includes("kp") ? "sticking-limits" : cols.includes("t") ? "traces" : null;
      if (kind) document.querySelector(`input[name=kind][value=${kind}]`).checked = true;
      syncKind();
    });
  }
}

function syncKind() {
  const trace = document.querySelector("input[name=kind]:checked").value === "traces";
  $("#meta-label").hidden = !trace;
}

async function upload() {
  const kind = document.querySelector("input[name=kind]:checked").value;
  const text = await state.file.text();
  const headers = { "Content-Type": "text/csv" };
  const meta = $("#meta").value.trim();
  if (kind === "traces" && meta) headers["Experiment-Metadata"] = meta.replace(/\s*\n\s*/g, " ");
  const box = $("#upload-errors");
  try {
    const r = await (await api(`/v1/rigs/${state.rig.id}/${kind}`, { method: "POST", headers, body: text })).json();
    showProblem(box, null);
    say(kind === "traces" ? `Trace uploaded: ${r.rows} rows, motion ${r.analysis.motion.replace("_", " ")}.` : `Sticking limits uploaded: Fs+ ${r.estimate.fs_plus.level_n.toFixed(3)} N, Fs− ${r.estimate.fs_minus.level_n.toFixed(3)} N.`);
    setFile(null);
    $("#file").value = "";
    await loadUploads();
    if (kind === "sticking-limits") await showLimits(r.id);
    if (kind === "traces") $("#fit-trace").value = r.id;
    if (kind === "sticking-limits") $("#fit-limits").value = r.id;
  } catch (e) {
    showProblem(box, e, text);
    await loadUploads();
  }
}

// ---- fits, live over the event stream ----------------------------------------

async function startFit(form) {
  const f = new FormData(form);
  const body = { trace_id: f.get("trace_id"), family: f.get("family"), options: { max_evaluations: Number(f.get("max_evaluations")) } };
  if (f.get("sticking_limits_id")) body.sticking_limits_id = f.get("sticking_limits_id");
  const box = $("#fit-errors");
  try {
    const fit = await (await api("/v1/fits", { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) })).json();
    showProblem(box, null);
    watchFit(fit);
  } catch (e) {
    showProblem(box, e);
  }
}

function showFit(fit) {
  $("#live").hidden = false;
  $("#live-id").textContent = fit.id.slice(0, 8);
  const st = $("#live-status");
  st.textContent = fit.status;
  st.dataset.status = fit.status;
  const p = fit.progress || {};
  const max = (fit.options && fit.options.max_evaluations) || 1;
  $("#live-progress").max = max;
  $("#live-progress").value = Math.min(p.evaluations || 0, max);
  const bits = [`${p.evaluations || 0} evaluations (budget ${max})`, `${(p.elapsed_s || 0).toFixed(1)} s`];
  if (p.phase) bits.unshift(p.phase);
  if (p.best_cost != null) bits.push(`best cost ${p.best_cost.toPrecision(5)}`);
  if (fit.failure_reason) bits.push(fit.failure_reason);
  $("#live-text").textContent = bits.join(" · ");
}

// EventSource cannot send a bearer token: read the stream with fetch.
async function watchFit(fit) {
  state.fit = fit;
  showFit(fit);
  $("#live-done").hidden = true;
  const resp = await api(`/v1/fits/${fit.id}/events`, { headers: { Accept: "text/event-stream" } });
  const reader = resp.body.pipeThrough(new TextDecoderStream()).getReader();
  let buf = "";
  let last = fit;
  for (;;) {
    const { value, done } = await reader.read();
    if (done) break;
    buf += value;
    let cut;
    while ((cut = buf.indexOf("\n\n")) >= 0) {
      const block = buf.slice(0, cut);
      buf = buf.slice(cut + 2);
      let event = "message";
      let data = "";
      for (const line of block.split("\n")) {
        if (line.startsWith("event:")) event = line.slice(6).trim();
        else if (line.startsWith("data:")) data += line.slice(5).trim();
      }
      if (!data) continue;
      const doc = JSON.parse(data);
      if (event === "status") last = doc;
      else last = { ...last, progress: doc };
      showFit(last);
    }
  }
  if (last.status === "succeeded") {
    $("#live-done").hidden = false;
    say("Fit succeeded: its report is ready.");
    await loadModels();
  } else {
    say(`Fit ${last.status}${last.failure_reason ? `: ${last.failure_reason}` : ""}.`, true);
  }
}

async function openReport(fitId) {
  const html = await (await api(`/v1/fits/${fitId}/report.html`)).text();
  const frame = $("#report-frame");
  frame.srcdoc = html;
  const dl = $("#report-download");
  URL.revokeObjectURL(dl.href);
  dl.href = URL.createObjectURL(new Blob([html], { type: "text/html" }));
  dl.download = `stickslip-fit-${fitId}.html`;
  $("#report-dialog").showModal();
}

// ---- models over time: the friction drift plot --------------------------------

const SVG = "http://www.w3.org/2000/svg";
function el(name, attrs = {}, text) {
  const e = document.createElementNS(SVG, name);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text !== undefined) e.textContent = text;
  return e;
}

async function loadModels() {
  const list = await getJson(`/v1/rigs/${state.rig.id}/models`);
  const tb = $("#model-list");
  tb.replaceChildren();
  for (const m of [...list.models].reverse()) {
    const tr = tb.insertRow();
    tr.insertCell().textContent = new Date(m.created_at).toLocaleString();
    tr.insertCell().textContent = m.family;
    tr.insertCell().textContent = `${m.model.fs_plus_n.toFixed(3)} / ${m.model.fs_minus_n.toFixed(3)}`;
    tr.insertCell().textContent = `${m.model.slip_plus.f0_n.toFixed(3)} / ${m.model.slip_minus.f0_n.toFixed(3)}`;
    tr.insertCell().textContent = `${m.compensation.fs_plus_n.toFixed(3)} / ${m.compensation.fs_minus_n.toFixed(3)}`;
    const b = document.createElement("button");
    b.type = "button";
    b.textContent = "Report";
    b.addEventListener("click", () => openReport(m.fit_id));
    tr.insertCell().append(b);
  }
  if (!list.models.length) {
    const td = tb.insertRow().insertCell();
    td.colSpan = 6;
    td.className = "empty";
    td.textContent = "No model yet: upload a trace and start a fit.";
  }
  drawDrift(list.models);
}

// Fs± and F_o± of every model against its fit date: does the rig drift?
function drawDrift(models) {
  const box = $("#drift");
  box.replaceChildren();
  if (models.length === 0) return;
  const W = 720, H = 260, L = 64, R = 150, T = 16, B = 40;
  const series = [
    { name: "Fs+ static", cls: "plus", get: (m) => m.model.fs_plus_n },
    { name: "Fo+ slipping", cls: "plus dashed", get: (m) => m.model.slip_plus.f0_n },
    { name: "Fs− static", cls: "minus", get: (m) => m.model.fs_minus_n },
    { name: "Fo− slipping", cls: "minus dashed", get: (m) => m.model.slip_minus.f0_n },
  ];
  const ts = models.map((m) => Date.parse(m.created_at));
  let t0 = Math.min(...ts), t1 = Math.max(...ts);
  if (t1 - t0 < 60e3) { t0 -= 30e3; t1 += 30e3; }
  const vals = models.flatMap((m) => series.map((s) => s.get(m)));
  let lo = Math.min(0, ...vals), hi = Math.max(0, ...vals);
  const pad = 0.08 * (hi - lo || 1); lo -= pad; hi += pad;
  const x = (t) => L + ((t - t0) / (t1 - t0)) * (W - L - R);
  const y = (v) => T + ((hi - v) / (hi - lo)) * (H - T - B);
  const svg = el("svg", { viewBox: `0 0 ${W} ${H}`, role: "img", "aria-labelledby": "drift-title", class: "drift-svg" });
  svg.append(el("title", { id: "drift-title" }, "Friction drift: static and slipping levels of every model against its fit date"));
  const axis = el("g", { class: "axis" });
  axis.append(el("line", { x1: L, y1: y(0), x2: W - R, y2: y(0), class: "zero" }));
  axis.append(el("line", { x1: L, y1: T, x2: L, y2: H - B }));
  axis.append(el("line", { x1: L, y1: H - B, x2: W - R, y2: H - B }));
  const step = niceStep((hi - lo) / 5);
  for (let v = Math.ceil(lo / step) * step; v <= hi; v += step) {
    axis.append(el("line", { x1: L - 4, y1: y(v), x2: L, y2: y(v) }));
    axis.append(el("text", { x: L - 8, y: y(v) + 4, "text-anchor": "end" }, (+v.toFixed(6)).toString()));
  }
  for (const t of [t0, (t0 + t1) / 2, t1]) {
    axis.append(el("text", { x: x(t), y: H - B + 18, "text-anchor": "middle" }, new Date(t).toLocaleString([], { dateStyle: "short", timeStyle: "short" })));
  }
  axis.append(el("text", { x: 14, y: (T + H - B) / 2, transform: `rotate(-90 14 ${(T + H - B) / 2})`, "text-anchor": "middle" }, "level (N)"));
  axis.append(el("text", { x: (L + W - R) / 2, y: H - 4, "text-anchor": "middle" }, "fit date"));
  svg.append(axis);
  series.forEach((s, i) => {
    const g = el("g", { class: `series ${s.cls}`, "data-series": s.name });
    const pts = models.map((m, k) => `${x(ts[k])},${y(s.get(m))}`);
    g.append(el("polyline", { points: pts.join(" ") }));
    models.forEach((m, k) => g.append(el("circle", { cx: x(ts[k]), cy: y(s.get(m)), r: 4 }, undefined)));
    const ly = T + 14 + i * 20;
    g.append(el("line", { x1: W - R + 16, y1: ly - 4, x2: W - R + 40, y2: ly - 4 }));
    g.append(el("text", { x: W - R + 46, y: ly, class: "legend" }, s.name));
    svg.append(g);
  });
  box.append(svg);
}

function niceStep(raw) {
  const p = 10 ** Math.floor(Math.log10(raw || 1));
  for (const m of [1, 2, 5, 10]) if (m * p >= raw) return m * p;
  return 10 * p;
}

// ---- wiring -------------------------------------------------------------------

function wire() {
  $("#token-form").addEventListener("submit", (e) => { e.preventDefault(); useToken($("#token").value.trim()); });
  $("#forget").addEventListener("click", () => {
    sessionStorage.removeItem("stickslip-token");
    state.token = "";
    $("#app").hidden = true;
    $("#forget").hidden = true;
    $("#token").placeholder = "paste the token from “stickslip token create”";
    say("Token forgotten.");
  });
  $("#rig-form").addEventListener("submit", (e) => { e.preventDefault(); createRig(e.target); });
  const drop = $("#drop");
  drop.addEventListener("dragover", (e) => { e.preventDefault(); drop.classList.add("over"); });
  drop.addEventListener("dragleave", () => drop.classList.remove("over"));
  drop.addEventListener("drop", (e) => { e.preventDefault(); drop.classList.remove("over"); if (e.dataTransfer.files[0]) setFile(e.dataTransfer.files[0]); });
  drop.addEventListener("keydown", (e) => { if (e.key === "Enter" || e.key === " ") { e.preventDefault(); $("#file").click(); } });
  $("#file").addEventListener("change", (e) => setFile(e.target.files[0] || null));
  document.querySelectorAll("input[name=kind]").forEach((r) => r.addEventListener("change", syncKind));
  $("#upload-form").addEventListener("submit", (e) => { e.preventDefault(); if (state.file) upload(); });
  $("#fit-form").addEventListener("submit", (e) => { e.preventDefault(); startFit(e.target); });
  $("#open-report").addEventListener("click", () => openReport(state.fit.id));
  $("#report-close").addEventListener("click", () => $("#report-dialog").close());
  syncKind();
  if (state.token) useToken(state.token);
}

wire();
