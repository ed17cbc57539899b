// Shared helpers of the dashboard pages: the API client, formatting, badges and the nav bar.
// No framework and no CDN: plain ES modules served from static/.

const body = document.body;
// The API lives beside the dashboard (/dashboard -> /api/v1); a page may override it.
export const API_BASE = new URL(body.dataset.api || "../api/v1/", window.location.href);

export class ApiError extends Error {
  constructor(status, detail) {
    super(`${status}: ${detail}`);
    this.status = status;
    this.detail = detail;
  }
}

/** The absolute URL of an API path with its query parameters (empty values are left out). */
export function apiUrl(path, params = {}) {
  const url = new URL(path, API_BASE);
  for (const [key, value] of Object.entries(params)) {
    if (value !== undefined && value !== null && value !== "") url.searchParams.set(key, value);
  }
  return url;
}

/** GET a JSON document; a 4xx/5xx becomes an ApiError carrying the server's reason. */
export async function getJson(path, params = {}) {
  const response = await fetch(apiUrl(path, params), { headers: { Accept: "application/json" } });
  if (!response.ok) {
    let detail = response.statusText;
    try {
      const data = await response.json();
      detail = typeof data.detail === "string" ? data.detail : JSON.stringify(data.detail);
    } catch (_) {
      // The body was not JSON; keep the status text.
    }
    throw new ApiError(response.status, detail);
  }
  return response.json();
}

/** A list endpoint answers a Page {items, total} or a bare array; both become an array. */
export function itemsOf(data) {
  return Array.isArray(data) ? data : (data.items || []);
}

/** Build an element: el("td", {class: "num"}, "1.5", child...). Text is never parsed as HTML. */
export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs)) {
    if (value === undefined || value === null || value === false) continue;
    if (key === "class") node.className = value;
    else if (key.startsWith("on")) node.addEventListener(key.slice(2), value);
    else node.setAttribute(key, value === true ? "" : value);
  }
  for (const child of children.flat()) {
    if (child === undefined || child === null) continue;
    node.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
  return node;
}

/** A number with a fixed number of decimals and its unit, or an en dash when absent. */
export function fmt(value, digits = 1, unit = "") {
  if (value === undefined || value === null || Number.isNaN(value)) return "\u2013";
  const text = Number(value).toFixed(digits);
  return unit ? `${text} ${unit}` : text;
}

export function fmtTime(iso) {
  if (!iso) return "\u2013";
  const date = new Date(iso);
  if (Number.isNaN(date.getTime())) return iso;
  return date.toISOString().replace("T", " ").slice(0, 19) + " UTC";
}

export function fmtPose(pose) {
  if (!pose) return "\u2013";
  const theta = pose.theta_deg === null || pose.theta_deg === undefined
    ? "" : `, ${fmt(pose.theta_deg, 1)}\u00b0`;
  return `(${fmt(pose.x_mm, 1)}, ${fmt(pose.y_mm, 1)}) mm${theta}`;
}

export const STATUSES = ["running", "succeeded", "failed", "cancelled", "interrupted"];

export function statusBadge(status) {
  const known = STATUSES.includes(status) ? status : "other";
  return el("span", { class: `badge badge-${known}`, "data-status": status }, status);
}

export function showError(where, error) {
  where.replaceChildren(el("div", { class: "error", role: "alert" }, `Error: ${error.message}`));
}

/** Point the nav bar's "3D console" link at the viser scene the health endpoint reports. */
export async function linkConsole() {
  const link = document.getElementById("console-link");
  if (!link) return;
  try {
    const health = await getJson("health");
    if (health.scene_url) {
      link.href = health.scene_url;
      link.title = health.scene_url;
      return;
    }
    link.classList.add("disabled");
    link.title = "the 3D console is not running (scene disabled in the settings)";
  } catch (error) {
    link.title = `health check failed: ${error.message}`;
  }
}
