// Table I (Exp 1) and Table II (Exp 2) aggregates per controller, as the summary endpoints
// compute them
// (the same numbers the experiment reports print); this page only formats them.

import { el, fmt, getJson, linkConsole, showError } from "./api.js";

const TABLE1 = [["n_trials", 0], ["avg_mm", 2], ["std_mm", 2], ["max_mm", 2],
  ["acc_1_5_pct", 1], ["acc_3_5_pct", 1]];
const TABLE2 = [["n_trials", 0], ["position_avg_mm", 2], ["position_std_mm", 2],
  ["orientation_avg_deg", 2], ["orientation_std_deg", 2], ["mean_time_s", 1]];

function fill(id, rows, columns) {
  const tbody = document.querySelector(`#${id} tbody`);
  if (!rows.length) {
    tbody.replaceChildren(el("tr", {}, el("td", { colspan: columns.length + 1, class: "empty" },
      "No finished trials yet.")));
    return;
  }
  tbody.replaceChildren(...rows.map((r) => el("tr", { "data-controller": r.controller },
    el("td", {}, r.controller),
    columns.map(([key, digits]) => el("td", { class: "num" }, fmt(r[key], digits))))));
}

async function main() {
  linkConsole();
  try {
    const [table1, table2] = await Promise.all([getJson("summary/table1"),
      getJson("summary/table2")]);
    fill("table1", table1, TABLE1);
    fill("table2", table2, TABLE2);
    document.body.dataset.ready = "true";
  } catch (error) {
    showError(document.getElementById("message"), error);
  }
}

main();
