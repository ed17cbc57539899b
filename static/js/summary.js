// Table I (Exp 1) and Table II (Exp 2) aggregates per controller, as the summary endpoints
// compute them (the same numbers the experiment reports print), and every interactive
// trial per controller and model; this page only formats them.

import { el, fmt, getJson, itemsOf, linkConsole, showError } from "./api.js";

const TABLE1 = [["n_trials", 0], ["avg_mm", 2], ["std_mm", 2], ["max_mm", 2],
  ["acc_1_5_pct", 1], ["acc_3_5_pct", 1]];
const INTERACTIVE = [["n_trials", 0], ["n_succeeded", 0], ["n_failed", 0], ["n_cancelled", 0],
  ["success_rate_pct", 1], ["avg_mm", 2], ["std_mm", 2], ["max_mm", 2]];
const TABLE2 = [["n_trials", 0], ["position_avg_mm", 2], ["position_std_mm", 2],
  ["orientation_avg_deg", 2], ["orientation_std_deg", 2], ["mean_time_s", 1]];

function modelName(r) {
  if (r.model_id === null) return "(deleted model)";
  return `${r.model_name || "model"} #${r.model_id}`;
}

// `labels(r)`: the leading text cells of a row (the controller, and the model where given).
function fill(id, rows, columns, labels = (r) => [r.controller]) {
  const tbody = document.querySelector(`#${id} tbody`);
  const width = document.querySelectorAll(`#${id} thead th`).length;
  if (!rows.length) {
    tbody.replaceChildren(el("tr", {}, el("td", { colspan: width, class: "empty" },
      "No finished trials yet.")));
    return;
  }
  tbody.replaceChildren(...rows.map((r) => el("tr", {
    "data-controller": r.controller, "data-model-id": r.model_id ?? undefined },
  labels(r).map((text) => el("td", {}, text)),
  columns.map(([key, digits]) => el("td", { class: "num" }, fmt(r[key], digits))))));
}

const rigSelect = document.querySelector("#filters select[name=rig]");

// Rigs are different catheters: their trials can be summarised apart (?rig= in the URL).
async function fillRigs() {
  try {
    for (const r of itemsOf(await getJson("rigs"))) {
      const label = r.this_console ? `${r.rig_id} (this console)` : r.rig_id;
      rigSelect.append(el("option", { value: r.rig_id }, label));
    }
  } catch (_) {
    // No rig list: the tables still show every rig's trials.
  }
  rigSelect.value = new URLSearchParams(window.location.search).get("rig") || "";
}

async function load() {
  const rig = rigSelect.value;
  window.history.replaceState(null, "", rig ? `?rig=${encodeURIComponent(rig)}`
    : window.location.pathname);
  try {
    const [table1, table2, interactive] = await Promise.all([
      getJson("summary/table1", { rig }), getJson("summary/table2", { rig }),
      getJson("summary/interactive", { rig })]);
    fill("table1", table1, TABLE1);
    fill("table2", table2, TABLE2);
    fill("interactive", interactive, INTERACTIVE, (r) => [r.controller, modelName(r)]);
    document.body.dataset.ready = "true";
  } catch (error) {
    showError(document.getElementById("message"), error);
  }
}

async function main() {
  linkConsole();
  await fillRigs();
  rigSelect.addEventListener("change", load);
  await load();
}

main();
