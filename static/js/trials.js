// The trial-history table: filters, sorting and paging live in the page's query string,
// so a filtered view can be bookmarked; the CSV link exports the same filtered set.

import {
  STATUSES, apiUrl, el, fmt, fmtPose, fmtTime, getJson, itemsOf, linkConsole, showError,
  statusBadge,
} from "./api.js";

const FILTERS = ["rig", "controller", "model_id", "status", "experiment", "since", "until"];
const DEFAULT_SORT = "-id";
const form = document.getElementById("filters");
const tbody = document.querySelector("#trials tbody");
const message = document.getElementById("message");

function readQuery() {
  const q = new URLSearchParams(window.location.search);
  return {
    filters: Object.fromEntries(FILTERS.map((name) => [name, q.get(name) || ""])),
    sort: q.get("sort") || DEFAULT_SORT,
    limit: Number(q.get("limit")) || 25,
    offset: Number(q.get("offset")) || 0,
  };
}

let view = readQuery();

// datetime-local has no zone; the dashboard shows and filters in UTC.
function toIso(local) {
  return local ? `${local.length === 16 ? `${local}:00` : local}Z` : "";
}

function apiParams() {
  const params = { ...view.filters, sort: view.sort, limit: view.limit, offset: view.offset };
  params.since = toIso(view.filters.since);
  params.until = toIso(view.filters.until);
  return params;
}

function writeQuery() {
  const q = new URLSearchParams();
  for (const [key, value] of Object.entries({ ...view.filters, sort: view.sort,
    limit: view.limit, offset: view.offset })) {
    if (value !== "" && !(key === "sort" && value === DEFAULT_SORT) && !(key === "offset" && !value)
      && !(key === "limit" && value === 25)) q.set(key, value);
  }
  const search = q.toString();
  window.history.replaceState(null, "", search ? `?${search}` : window.location.pathname);
}

function fillForm() {
  for (const name of FILTERS) form.elements[name].value = view.filters[name];
  form.elements.limit.value = String(view.limit);
}

async function fillChoices() {
  const status = form.elements.status;
  for (const s of STATUSES) status.append(el("option", { value: s }, s));
  const [controllers, models, rigs] = await Promise.allSettled(
    [getJson("controllers"), getJson("models"), getJson("rigs")]);
  if (rigs.status === "fulfilled") {
    // Every rig that wrote to the store; this console's own is marked.
    for (const r of itemsOf(rigs.value)) {
      const label = r.this_console ? `${r.rig_id} (this console)` : r.rig_id;
      form.elements.rig.append(el("option", { value: r.rig_id }, label));
    }
  }
  if (controllers.status === "fulfilled") {
    for (const c of itemsOf(controllers.value)) {
      form.elements.controller.append(el("option", { value: c.name }, c.name));
    }
  }
  if (models.status === "fulfilled") {
    for (const m of itemsOf(models.value)) {
      form.elements.model_id.append(el("option", { value: m.id }, `${m.name} #${m.id} (${m.kind})`));
    }
  }
  fillForm();
}

function markSort() {
  for (const th of document.querySelectorAll("#trials th[data-sort]")) {
    const key = th.dataset.sort;
    const state = view.sort === key ? "ascending" : view.sort === `-${key}` ? "descending" : "none";
    th.setAttribute("aria-sort", state);
  }
}

/** Order a page's rows as the sort header says (nulls last). The server sorts across pages;
 *  this keeps the shown page consistent with the header even where it does not. */
function ordered(items, sort) {
  const key = sort.replace(/^-/, "");
  const sign = sort.startsWith("-") ? -1 : 1;
  const rank = (v) => (v === null || v === undefined ? 1 : 0);
  return [...items].sort((a, b) => {
    const byNull = rank(a[key]) - rank(b[key]);
    if (byNull || rank(a[key])) return byNull;
    return a[key] < b[key] ? -sign : a[key] > b[key] ? sign : 0;
  });
}

function row(trial) {
  const link = `trial.html?id=${encodeURIComponent(trial.id)}`;
  return el("tr", { "data-trial-id": trial.id },
    el("td", {}, el("a", { href: link }, `#${trial.id}`)),
    el("td", {}, fmtTime(trial.started_at)),
    el("td", {}, trial.rig_id),
    el("td", {}, trial.experiment || "\u2013"),
    el("td", {}, trial.controller),
    el("td", {}, trial.model_id === null ? "\u2013" : `#${trial.model_id}`),
    el("td", {}, statusBadge(trial.status)),
    el("td", {}, fmtPose(trial.target)),
    el("td", {}, fmtPose(trial.final_pose)),
    el("td", { class: "num" }, fmt(trial.position_error_mm, 2)),
    el("td", { class: "num" }, fmt(trial.orientation_error_deg, 2)),
    el("td", { class: "num" }, fmt(trial.time_to_stable_s, 1)),
    el("td", {}, el("a", { href: apiUrl(`trials/${trial.id}/samples.csv`), download: "" }, "CSV")));
}

async function load() {
  writeQuery();
  markSort();
  const { offset, limit, ...csvParams } = apiParams();
  document.getElementById("csv-link").href = apiUrl("trials/export.csv", csvParams);
  try {
    const page = await getJson("trials", apiParams());
    const items = ordered(itemsOf(page), view.sort);
    const total = page.total ?? items.length;
    tbody.replaceChildren(...items.map(row));
    if (!items.length) {
      tbody.append(el("tr", {}, el("td", { colspan: 13, class: "empty" }, "No trials match.")));
    }
    const pages = Math.max(1, Math.ceil(total / view.limit));
    const current = Math.floor(view.offset / view.limit) + 1;
    document.getElementById("page-info").textContent =
      `Page ${current} of ${pages} \u00b7 ${total} trial${total === 1 ? "" : "s"}`;
    document.getElementById("prev").disabled = view.offset <= 0;
    document.getElementById("next").disabled = view.offset + view.limit >= total;
    message.replaceChildren();
  } catch (error) {
    showError(message, error);
  }
}

form.addEventListener("submit", (event) => {
  event.preventDefault();
  for (const name of FILTERS) view.filters[name] = form.elements[name].value;
  view.limit = Number(form.elements.limit.value);
  view.offset = 0;
  load();
});
form.addEventListener("reset", () => {
  view = { filters: Object.fromEntries(FILTERS.map((n) => [n, ""])), sort: DEFAULT_SORT,
    limit: 25, offset: 0 };
  setTimeout(() => { fillForm(); load(); });
});
for (const th of document.querySelectorAll("#trials th[data-sort]")) {
  th.tabIndex = 0;
  const toggle = () => {
    const key = th.dataset.sort;
    view.sort = view.sort === `-${key}` ? key : `-${key}`;
    view.offset = 0;
    load();
  };
  th.addEventListener("click", toggle);
  th.addEventListener("keydown", (event) => { if (event.key === "Enter") toggle(); });
}
document.getElementById("prev").addEventListener("click", () => {
  view.offset = Math.max(0, view.offset - view.limit);
  load();
});
document.getElementById("next").addEventListener("click", () => {
  view.offset += view.limit;
  load();
});

fillForm();
fillChoices();
linkConsole();
load();
