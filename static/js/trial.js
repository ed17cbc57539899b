// One trial: its facts, the trajectory (target, planned, measured), the error to the target
// against time, and the commanded and measured pressures of both chambers.

import {
  apiUrl, el, fmt, fmtPose, fmtTime, getJson, linkConsole, showError, statusBadge,
} from "./api.js";
import { headingSegment, plot } from "./plot.js";

const COLORS = {
  target: "#d7263d", planned: "#1f6fd6", measured: "#1a9b50", initial: "#777777",
  p1: "#e07b00", p2: "#7a3fc4",
};

const trialId = new URLSearchParams(window.location.search).get("id");

function pointsOf(samples, key) {
  return samples.filter((s) => s[key]).map((s) => [s[key].x_mm, s[key].y_mm]);
}

function facts(trial) {
  const rows = [
    ["Status", statusBadge(trial.status)],
    ["Rig", trial.rig_id],
    ["Controller", trial.controller],
    ["Model", trial.model_id === null ? "\u2013" : `#${trial.model_id}`],
    ["Experiment", trial.experiment || "\u2013"],
    ["Target", fmtPose(trial.target)],
    ["Initial pose", fmtPose(trial.initial_pose)],
    ["Final pose", fmtPose(trial.final_pose)],
    ["Position error", fmt(trial.position_error_mm, 2, "mm")],
    ["Orientation error", fmt(trial.orientation_error_deg, 2, "deg")],
    ["Time to stable", fmt(trial.time_to_stable_s, 1, "s")],
    ["Imaging budget", `${trial.images_used ?? "\u2013"} used of ${trial.imaging_budget}`],
    ["Stage offset", fmt(trial.stage_offset_mm, 1, "mm")],
    ["Plan steps", `${trial.steps} (${trial.clipped_steps ?? 0} clipped)`],
    ["Started", fmtTime(trial.started_at)],
    ["Finished", fmtTime(trial.finished_at)],
    ["Operator", trial.operator],
    ["Model hash", trial.model_hash ? trial.model_hash.slice(0, 12) : "\u2013"],
    ["Software", trial.software_version],
  ];
  if (trial.error) rows.push(["Error", trial.error]);
  return rows.flatMap(([name, value]) => [el("dt", {}, name), el("dd", {}, value)]);
}

function drawTrajectory(trial, samples) {
  const target = [[trial.target.x_mm, trial.target.y_mm]];
  const finalPose = trial.final_pose;
  plot(document.getElementById("trajectory-plot"), [
    { name: "planned (predicted)", points: pointsOf(samples, "predicted_pose"),
      color: COLORS.planned, dash: "6 4", marker: "circle", radius: 2 },
    { name: "measured", points: pointsOf(samples, "measured_pose"), color: COLORS.measured,
      marker: "circle", radius: 3 },
    { name: "final pose", points: finalPose ? [[finalPose.x_mm, finalPose.y_mm]] : [],
      color: COLORS.measured, line: false, radius: 5 },
    { name: "final heading", points: headingSegment(finalPose), color: COLORS.measured, width: 3 },
    { name: "initial pose", points: trial.initial_pose
      ? [[trial.initial_pose.x_mm, trial.initial_pose.y_mm]] : [], color: COLORS.initial,
    line: false },
    { name: "target", points: target, color: COLORS.target, line: false, marker: "cross" },
    { name: "target heading", points: headingSegment(trial.target), color: COLORS.target,
      width: 3 },
  ], { xLabel: "x (mm)", yLabel: "y (mm)", equal: true, title: "trajectory" });
}

function drawError(trial, samples) {
  const err = (key) => samples.filter((s) => s[key]).map((s) => [s.time_s,
    Math.hypot(s[key].x_mm - trial.target.x_mm, s[key].y_mm - trial.target.y_mm)]);
  plot(document.getElementById("error-plot"), [
    { name: "measured", points: err("measured_pose"), color: COLORS.measured, marker: "circle" },
    { name: "predicted", points: err("predicted_pose"), color: COLORS.planned, dash: "6 4" },
  ], { xLabel: "time (s)", yLabel: "error (mm)", title: "error against time" });
}

function drawPressures(samples) {
  const series = [];
  for (const [i, name] of [[0, "p1"], [1, "p2"]]) {
    series.push({ name: `${name} commanded`, color: COLORS[name], dash: "6 4",
      points: samples.filter((s) => s.commanded_kpa?.length > i)
        .map((s) => [s.time_s, s.commanded_kpa[i]]) });
    series.push({ name: `${name} measured`, color: COLORS[name],
      points: samples.filter((s) => s.measured_kpa?.length > i)
        .map((s) => [s.time_s, s.measured_kpa[i]]) });
  }
  plot(document.getElementById("pressure-plot"), series,
    { xLabel: "time (s)", yLabel: "pressure (kPa)", title: "pressures" });
}

async function main() {
  linkConsole();
  const message = document.getElementById("message");
  if (!trialId) {
    showError(message, new Error("no trial id in the address (trial.html?id=N)"));
    return;
  }
  try {
    const trial = await getJson(`trials/${encodeURIComponent(trialId)}`);
    document.title = `Trial ${trial.id} \u00b7 Catheter console`;
    document.getElementById("title").replaceChildren(`Trial #${trial.id} `,
      statusBadge(trial.status));
    document.getElementById("facts").replaceChildren(...facts(trial));
    document.getElementById("provenance").textContent = JSON.stringify(trial.provenance, null, 2);
    document.getElementById("csv-link").href = apiUrl(`trials/${trial.id}/samples.csv`);
    document.getElementById("mcap-link").href = apiUrl(`trials/${trial.id}/export.mcap`);
    const samples = [...(trial.samples || [])].sort((a, b) => a.seq - b.seq);
    drawTrajectory(trial, samples);
    drawError(trial, samples);
    drawPressures(samples);
    document.body.dataset.ready = "true";
  } catch (error) {
    showError(message, error);
  }
}

main();
