// pickpoint farm page: every cell in the shared store (GET /api/v1/farm/cells), refreshed every
// 5 s. Plain JS, no build step; the token (if the service asks for one) is the dashboard's.
"use strict";

const API = "/api/v1";
const TOKEN_KEY = "pickpoint.token";
const REFRESH_MS = 5000;
const $ = (id) => document.getElementById(id);
const esc = (s) => String(s).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]);
let token = sessionStorage.getItem(TOKEN_KEY) || "";
window.pickpoint = { refreshes: 0 };

async function api(path) {
  const headers = token ? { Authorization: `Bearer ${token}` } : {};
  const r = await fetch(API + path, { headers });
  if (r.status === 401) { const d = $("token-dialog"); if (!d.open) d.showModal(); throw new Error("a token is needed"); }
  const data = await r.json();
  if (!r.ok) throw new Error((data && data.detail) || r.statusText);
  return data;
}

$("token-form").addEventListener("submit", () => {
  token = $("token").value.trim();
  sessionStorage.setItem(TOKEN_KEY, token);
  refresh();
});

function ago(iso) {
  if (!iso) return "never";
  const s = Math.max(0, (Date.now() - Date.parse(iso)) / 1000);
  if (s < 90) return `${Math.round(s)} s ago`;
  if (s < 5400) return `${Math.round(s / 60)} min ago`;
  return new Date(iso).toISOString().replace("T", " ").slice(0, 16) + " UTC";
}

// only http(s) links: the URL comes from the store, which any cell of the farm writes
const safeUrl = (u) => (u && /^https?:\/\/[^\s"'<>]+$/.test(u) ? u : null);

// The cell's live status on the farm's broker (its retained pickpoint/<cell>/status), or a dash.
function mqtt(m) {
  if (!m) return '<span class="muted">–</span>';
  const cls = m.state === "online" ? "ok" : "bad";
  const why = m.reason ? ` (${esc(m.reason)})` : "";
  return `<span class="badge ${cls}" data-mqtt="${esc(m.state)}">${esc(m.state)}${why}</span>`;
}

function row(c) {
  const stateClass = c.online ? (c.state === "stopped" || c.state === "fault" ? "warn" : "ok") : "bad";
  const rate = c.success_rate == null ? "–" : `${Math.round(c.success_rate * 100)} %`;
  const cycle = c.median_cycle_s == null ? "–" : `${c.median_cycle_s.toFixed(1)} s`;
  const last = c.last_attempt_at ? `${ago(c.last_attempt_at)} · ${esc(c.last_outcome)}` : "–";
  const url = safeUrl(c.url);
  const link = url ? `<a href="${esc(url)}/" target="_blank" rel="noopener">open</a>` : '<span class="muted">no PICKPOINT_CELL_URL</span>';
  return `<tr data-cell="${esc(c.cell)}" data-online="${c.online}">` +
    `<td><b>${esc(c.cell)}</b>${c.this ? ' <span class="muted">(this)</span>' : ""}</td>` +
    `<td><span class="badge ${stateClass}">${esc(c.state)}</span></td>` +
    `<td>${mqtt(c.mqtt)}</td>` +
    `<td>${ago(c.last_seen)}</td><td>${c.picked_today}</td><td>${c.failed_today}</td>` +
    `<td>${rate}</td><td>${cycle}</td><td>${last}</td><td>${link}</td></tr>`;
}

async function refresh() {
  try {
    const farm = await api("/farm/cells");
    $("cells").querySelector("tbody").innerHTML = farm.cells.map(row).join("") ||
      '<tr><td colspan="10" class="muted">no cell in the store yet</td></tr>';
    $("farm-count").textContent = `cells: ${farm.count}`;
    const online = farm.cells.filter((c) => c.online).length;
    $("farm-online").textContent = `online: ${online}`;
    $("farm-online").className = `badge ${online === farm.count ? "ok" : "warn"}`;
    $("day-start").textContent = farm.day_start.replace("T", " ").slice(0, 16) + " UTC";
    $("farm-updated").textContent = `updated ${new Date().toLocaleTimeString()}`;
    $("problems").hidden = true;
    window.pickpoint.refreshes += 1;
  } catch (e) {
    $("problems").textContent = `farm: ${e.message}`;
    $("problems").hidden = false;
  }
}

refresh();
setInterval(refresh, REFRESH_MS);
