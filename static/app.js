// pickpoint operator dashboard: plain JS against /api/v1 (REST + WebSocket), no build step.
"use strict";

const API = "/api/v1";
const TOKEN_KEY = "pickpoint.token";
const $ = (id) => document.getElementById(id);
const mm = (v) => (v == null ? "–" : v.map((x) => Math.round(x * 1000)).join(", "));
const esc = (s) => String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" })[c]);

// What the browser received and drew, for people (the rates line) and tests.
// telemetry/renders: the shown rate's window (reset every 10 s); the totals only grow
const stats = { telemetry: 0, events: 0, renders: 0, since: performance.now(), wsOpen: false,
                telemetryTotal: 0, rendersTotal: 0 };
window.pickpoint = { stats };

let token = sessionStorage.getItem(TOKEN_KEY) || "";
let methods = [], colours = {}, fruits = [], jobId = null, ws = null;

// ---------------------------------------------------------------- REST

class ApiError extends Error {
  constructor(status, detail) { super(`${status}: ${detail}`); this.status = status; }
}

async function api(path, { method = "GET", body } = {}) {
  const headers = {};
  if (token) headers.Authorization = `Bearer ${token}`;
  if (body !== undefined) headers["Content-Type"] = "application/json";
  const r = await fetch(API + path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
  if (r.status === 401) { askToken(); throw new ApiError(401, "a token is needed"); }
  const type = r.headers.get("content-type") || "";
  const data = type.includes("json") ? await r.json() : await r.text();
  if (!r.ok) throw new ApiError(r.status, (data && data.detail) || r.statusText);
  return data;
}

function toast(text, error = false) {
  const t = $("toast");
  t.textContent = text; t.className = error ? "toast error" : "toast"; t.hidden = false;
  clearTimeout(toast.timer); toast.timer = setTimeout(() => (t.hidden = true), error ? 6000 : 2500);
}

async function act(label, path, body) {
  try { const r = await api(path, { method: "POST", body }); toast(`${label}: ok`); return r; }
  catch (e) { toast(`${label}: ${e.message}`, true); throw e; }
}

function askToken() {
  const d = $("token-dialog");
  if (!d.open) d.showModal();
}

$("token-form").addEventListener("submit", () => {
  token = $("token").value.trim();
  sessionStorage.setItem(TOKEN_KEY, token);
  startSession().then(() => { startStreams(); connect(); }); refreshAll();
});

// The camera streams (<img>) and the WebSocket cannot send the Authorization header, and a
// token never goes in a URL: POST /session (with the header) sets a viewer-only, HttpOnly,
// SameSite=Strict cookie that they carry instead. Renewed well before it expires.
async function startSession() {
  try {
    const s = await api("/session", { method: "POST" });
    clearTimeout(startSession.timer);
    startSession.timer = setTimeout(startSession, Math.max(60, s.expires_in_s / 2) * 1000);
    return true;
  } catch (e) { return false; }  // 401: askToken() has opened the dialog
}

// ---------------------------------------------------------------- cameras

function startStreams() {
  for (const [name, el] of [["fixed", $("cam-fixed")], ["eih", $("cam-eih")]]) {
    el.onerror = () => setTimeout(() => startStream(name, el), 2000);  // no frame yet, or 401
    startStream(name, el);
  }
}
function startStream(name, el) {
  el.src = `${API}/cameras/${name}/stream.mjpg?annotated=true&quality=70&t=${Date.now()}`;
}

function drawOverlay(canvasId, boxKey) {
  const c = $(canvasId), g = c.getContext("2d");
  g.clearRect(0, 0, c.width, c.height);
  g.font = "bold 20px system-ui"; g.lineWidth = 3;
  for (const f of fruits) {
    const b = f[boxKey];
    if (!b) continue;
    const x = b[0], y = Math.min(c.height - 4, b[3] + 20), w = g.measureText(`#${f.id}`).width + 6;
    g.fillStyle = "rgba(17,24,39,.8)"; g.fillRect(x, y - 18, w, 22);
    g.fillStyle = "#facc15"; g.fillText(`#${f.id}`, x + 3, y);
  }
}

// ---------------------------------------------------------------- WebSocket

function connect() {
  if (ws) { ws.onclose = null; ws.close(); }
  const proto = location.protocol === "https:" ? "wss" : "ws";
  ws = new WebSocket(`${proto}://${location.host}${API}/ws`);
  ws.onopen = () => { stats.wsOpen = true; setBadge("ws-state", "WS: connected", "ok"); };
  ws.onclose = (e) => {
    stats.wsOpen = false;
    setBadge("ws-state", `WS: closed (${e.code})`, "bad");
    if (e.code === 1008) startSession().then((ok) => ok && setTimeout(connect, 2000));  // cookie gone
    else setTimeout(connect, 2000);
  };
  ws.onmessage = (m) => onMessage(JSON.parse(m.data));
}

function onMessage(msg) {
  if (msg.type === "telemetry") {
    stats.telemetry++; stats.telemetryTotal++;
    const d = msg.data;
    fruits = d.fruits || [];
    $("harvest-state").textContent = d.harvest.state;
    scheduleRender();
    return;
  }
  if (msg.type === "hello" || msg.type === "pong") return;
  stats.events++;
  logEvent(msg);
  if (msg.type === "harvest.job_started") { jobId = msg.data.job; refreshJob(); }
  if (msg.type === "harvest.attempt" || msg.type === "harvest.job_finished") { refreshJob(); refreshHarvests(); }
  if (msg.type.startsWith("model.")) refreshModels();
}

function logEvent(msg) {
  const li = document.createElement("li");
  const t = new Date(msg.time * 1000).toLocaleTimeString();
  let text = msg.type;
  if (msg.type === "harvest.state") text = `state → ${msg.data.state}`;
  else if (msg.type === "harvest.attempt") text = `attempt (${msg.data.method}): ${msg.data.outcome}${msg.data.detail ? " — " + msg.data.detail : ""}`;
  else if (msg.type === "harvest.plan") text = `plan: G = ${mm(msg.data.G)} mm`;
  li.textContent = `${t} ${text}`;
  const list = $("events");
  list.prepend(li);
  while (list.children.length > 40) list.lastChild.remove();
}

// ---------------------------------------------------------------- drawing (at most 5 Hz for tables)

let renderPending = false, lastTable = 0;
function scheduleRender() {
  if (renderPending) return;
  renderPending = true;
  requestAnimationFrame(() => {
    renderPending = false; stats.renders++; stats.rendersTotal++;
    drawOverlay("ovl-fixed", "box_fix"); drawOverlay("ovl-eih", "box_eih");
    const now = performance.now();
    if (now - lastTable > 200) { lastTable = now; renderFruits(); }
  });
}

function spread(f) {
  const gs = Object.values(f.estimates || {}).filter((e) => e.g).map((e) => e.g);
  let d = 0;
  for (let i = 0; i < gs.length; i++) for (let j = i + 1; j < gs.length; j++) d = Math.max(d, Math.hypot(...gs[i].map((v, k) => v - gs[j][k])));
  return gs.length > 1 ? Math.round(d * 1000) : null;
}

function renderFruits() {
  const head = `<tr><th>id</th><th>C_fix</th><th>C_eih</th>${methods.map((m) => `<th><span class="swatch" style="background:rgb(${(colours[m] || [0, 0, 0]).join(",")})"></span>G ${esc(m)}</th>`).join("")}<th>spread</th></tr>`;
  const thead = $("fruits").tHead;
  if (thead.innerHTML !== head) thead.innerHTML = head;
  $("fruits").tBodies[0].innerHTML = fruits.map((f) => `<tr data-fruit-id="${f.id}"><td>#${f.id}</td><td>${mm(f.c_fix)}</td><td>${mm(f.c_eih)}</td>${methods.map((m) => {
    const e = (f.estimates || {})[m];
    if (!(e && e.g)) return `<td class="muted" title="${esc(e ? e.error : "not run")}">–</td>`;
    const reach = e.reach_95_mm == null ? "" : ` <span class="muted" title="95 % region's longest semi-axis, mm">±${e.reach_95_mm.toFixed(1)}</span>`;
    return `<td>${mm(e.g)}${reach}</td>`;
  }).join("")}<td>${spread(f) ?? "–"}</td></tr>`).join("");
  const sel = $("fruit"), keep = sel.value;
  const ids = fruits.filter((f) => f.c_fix).map((f) => f.id);
  const opts = `<option value="all">all</option>${ids.map((i) => `<option value="${i}">#${i}</option>`).join("")}`;
  if (sel.dataset.opts !== opts) { sel.innerHTML = opts; sel.dataset.opts = opts; sel.value = ids.includes(+keep) ? keep : "all"; }
}

function setBadge(id, text, kind) { const b = $(id); b.textContent = text; b.className = `badge ${kind || ""}`; }

setInterval(() => {  // the rates line: what this browser received per second
  const s = (performance.now() - stats.since) / 1000;
  $("rates").textContent = `telemetry ${(stats.telemetry / s).toFixed(1)} Hz · redraws ${(stats.renders / s).toFixed(1)} Hz`;
  if (s > 10) { stats.telemetry = 0; stats.renders = 0; stats.since = performance.now(); }
}, 1000);

// ---------------------------------------------------------------- panels

async function refreshHealth() {
  try {
    const h = await api("/health");
    setBadge("health", `health: ${h.status}`, h.status === "ok" ? "ok" : "warn");
    setBadge("rig", `rig: ${h.rig}`, "");
    const p = $("problems");
    p.hidden = !h.problems.length; p.textContent = h.problems.join(" · ");
  } catch (e) { setBadge("health", "service unreachable", "bad"); }
}

async function refreshScene() {
  const s = await api("/scene");
  colours = s.method_colours;
  $("scene-off").hidden = s.enabled; $("scene").hidden = !s.enabled;
  if (s.enabled) {
    const url = `${location.protocol}//${location.hostname}:${s.port}/`;
    if ($("scene").dataset.src !== url) { $("scene").src = url; $("scene").dataset.src = url; $("scene-link").href = url; }
    $("scene-info").textContent = `${s.update_hz} Hz · ${s.clients} viewer(s)${s.recording ? " · recording " + s.recording : ""}`;
  }
}

async function loadMethods() {
  const f = await api("/fruits").catch(() => null);
  if (!f) return setTimeout(loadMethods, 2000);  // no perception yet
  methods = f.methods;
  $("method").innerHTML = methods.map((m) => `<option value="${esc(m)}">${esc(m)}</option>`).join("");
  if (methods.includes("sphere_fit")) $("method").value = "sphere_fit";
}

// On a farm's shared store /harvests is every cell's: this dashboard counts its own cell's,
// the one /farm/cells marks "this" (the farm page, farm.html, shows them all).
let cellId = null;
async function ownCell() {
  if (cellId == null) {
    const farm = await api("/farm/cells");
    const me = farm.cells.find((c) => c.this);
    if (me) { cellId = me.cell; $("cell").textContent = `cell: ${me.cell}`; }
  }
  return cellId;
}

async function refreshHarvests() {
  const cell = await ownCell();
  const h = await api(`/harvests?limit=10000${cell ? "&cell=" + encodeURIComponent(cell) : ""}`);
  // "started": stored before its first motion, not ended yet; neither picked nor failed
  const rows = h.attempts, picked = rows.filter((a) => a.outcome === "picked");
  const failed = rows.filter((a) => !["picked", "stopped", "started"].includes(a.outcome));
  $("n-picked").textContent = picked.length; $("n-failed").textContent = failed.length;
  $("success").textContent = picked.length + failed.length ? `${Math.round((100 * picked.length) / (picked.length + failed.length))}%` : "–";
  const cycles = picked.map((a) => a.detail.cycle_time_s).filter((c) => c != null).sort((a, b) => a - b);
  $("cycle").textContent = cycles.length ? `${cycles[Math.floor(cycles.length / 2)].toFixed(1)} s` : "–";
  $("attempts").tBodies[0].innerHTML = rows.slice(-8).reverse().map((a) => `<tr data-outcome="${esc(a.outcome)}"><td>${new Date(a.started_at).toLocaleTimeString()}</td><td>${esc(a.method)}</td><td class="${a.outcome === "picked" ? "outcome-picked" : "outcome-fail"}">${esc(a.outcome)}</td><td>${a.error_mm == null ? "–" : a.error_mm.toFixed(1) + " mm"}</td><td>${a.detail.cycle_time_s == null ? "–" : a.detail.cycle_time_s.toFixed(1) + " s"}</td></tr>`).join("");
}

async function refreshJob() {
  if (jobId == null) return;
  const j = await api(`/harvest/jobs/${jobId}`);
  const n = Array.isArray(j.request.fruits) ? j.request.fruits.length : null;
  const done = new Set(j.attempts.filter((a) => a.outcome !== "stopped").map((a) => JSON.stringify(a.detail.target))).size;
  const pct = n ? Math.min(100, (100 * done) / n) : j.status === "done" ? 100 : 50;
  $("job").innerHTML = `job #${j.id} (${esc(j.method)}, ${n ?? "all"} fruit): <b>${esc(j.status)}</b>${j.harvest_state ? " · " + esc(j.harvest_state) : ""} · ${j.attempts.length} attempt(s)${j.error ? " · " + esc(j.error) : ""}<div class="bar"><div style="width:${pct}%"></div></div>`;
  $("job").dataset.status = j.status;
  if (["queued", "running"].includes(j.status)) setTimeout(refreshJob, 1000);
}

async function refreshModels() {
  const m = await api("/models");
  const num = (v) => (v == null ? "–" : v.toFixed(2));
  $("models").tBodies[0].innerHTML = m.learners.map((l) => `<tr><td>${esc(l.method)}</td><td>${l.trained ? "✓" : "–"}</td><td>${l.dataset ? `${esc(l.dataset)} (${l.n_samples})` : "–"}</td><td title="held-out, ${l.splits ?? "–"} splits">${num(l.med_mm)}${l.med_mm_sd != null ? " ± " + num(l.med_mm_sd) : ""}</td><td>${num(l.paper_med_mm)}</td><td><button data-train="${esc(l.method)}">train</button></td></tr>`).join("");
  $("tasks").textContent = m.tasks.slice(-3).map((t) => `#${t.id} ${t.method}: ${t.status}${t.error ? " (" + t.error + ")" : ""}`).join(" · ");
}

async function refreshCalibration() {
  try {
    const c = await api("/calibration");
    const when = c.calibrated_at ? new Date(c.calibrated_at).toLocaleString() : "never (nominal mounting)";
    const res = Object.entries(c.residuals || {}).map(([k, r]) => `${k}: ${r.method}`).join(", ");
    $("calibration").innerHTML = `<b>${esc(c.source)}</b><br>calibrated: ${esc(when)} · ${c.files.length} file(s)${res ? "<br>" + esc(res) : ""}`;
  } catch (e) { $("calibration").textContent = e.message; }
}

function refreshAll() {
  refreshHealth(); refreshScene().catch(() => {}); loadMethods(); refreshHarvests().catch(() => {});
  refreshModels().catch(() => {}); refreshCalibration();
}

// ---------------------------------------------------------------- controls

async function emergencyStop() {
  $("estop").classList.add("sent");
  setTimeout(() => $("estop").classList.remove("sent"), 600);
  await act("EMERGENCY STOP", "/stop");
}
$("estop").addEventListener("click", emergencyStop);
document.addEventListener("keydown", (e) => {
  const typing = ["INPUT", "TEXTAREA", "SELECT"].includes(document.activeElement.tagName);
  if (e.key === "Escape" || (e.key === " " && !typing)) { e.preventDefault(); emergencyStop().catch(() => {}); }
});
$("start").addEventListener("click", async () => {
  const f = $("fruit").value;
  const job = await act("harvest", "/harvest/jobs", { method: $("method").value, fruits: f === "all" ? null : [+f] }).catch(() => null);
  if (job) { jobId = job.id; refreshJob(); }
});
$("home").addEventListener("click", () => act("home", "/home").catch(() => {}));
$("resume").addEventListener("click", () => act("resume", "/harvest/resume").catch(() => {}));
$("cancel").addEventListener("click", () => jobId != null && act("cancel", `/harvest/jobs/${jobId}/cancel`).catch(() => {}));
$("models").addEventListener("click", (e) => {
  const m = e.target.dataset.train;
  if (m) act(`train ${m}`, "/models/train", { method: m, dataset: $("dataset").value }).then(refreshModels).catch(() => {});
});

startSession().then(() => { startStreams(); connect(); }); refreshAll();
setInterval(refreshHealth, 2000);
setInterval(() => refreshScene().catch(() => {}), 5000);
setInterval(() => refreshHarvests().catch(() => {}), 15000);
