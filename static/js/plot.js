// A small SVG line/scatter plot: linear axes with round ticks, a legend, optional equal
// aspect (for trajectories in mm), and zoom, pan and hover values to explore it. Written
// for the dashboard; no external library.

const SVG_NS = "http://www.w3.org/2000/svg";
const MARGIN = { left: 58, right: 14, top: 12, bottom: 44 };

function svg(tag, attrs = {}, text) {
  const node = document.createElementNS(SVG_NS, tag);
  for (const [key, value] of Object.entries(attrs)) node.setAttribute(key, value);
  if (text !== undefined) node.textContent = text;
  return node;
}

/** Round tick values covering [lo, hi], about `count` of them (1-2-5 steps). */
export function niceTicks(lo, hi, count = 6) {
  if (!(hi > lo)) {
    const pad = Math.abs(lo) > 0 ? Math.abs(lo) * 0.1 : 1;
    return niceTicks(lo - pad, hi + pad, count);
  }
  const raw = (hi - lo) / count;
  const magnitude = 10 ** Math.floor(Math.log10(raw));
  const step = [1, 2, 5, 10].map((m) => m * magnitude).find((s) => s >= raw);
  const ticks = [];
  for (let t = Math.ceil(lo / step) * step; t <= hi + step * 1e-9; t += step) {
    ticks.push(Math.abs(t) < step * 1e-9 ? 0 : t);
  }
  return { ticks, step };
}

function extent(series, index) {
  let lo = Infinity;
  let hi = -Infinity;
  for (const s of series) {
    for (const p of s.points) {
      if (Number.isFinite(p[index])) {
        lo = Math.min(lo, p[index]);
        hi = Math.max(hi, p[index]);
      }
    }
  }
  return Number.isFinite(lo) ? [lo, hi] : [0, 1];
}

function padded([lo, hi], fraction) {
  const pad = (hi - lo) * fraction || 1;
  return [lo - pad, hi + pad];
}

function tickLabel(value, step) {
  const digits = Math.max(0, -Math.floor(Math.log10(step)));
  return value.toFixed(digits);
}

const ZOOM_STEP = 1.25;
const HOVER_PX = 14;

function fmtValue(value, span) {
  const digits = Math.max(0, Math.min(4, 2 - Math.floor(Math.log10(span || 1))));
  return value.toFixed(digits);
}

/**
 * Draw `series` into `container` (replacing its content), explorable: the mouse wheel (or
 * the + and - buttons) zooms around the pointer, dragging pans, a double click (or "reset")
 * shows everything again, and hovering shows the values of the nearest point.
 * Each series: {name, points: [[x, y], ...], color, dash?, marker? ("circle" | "cross" |
 * "none"), line? (default true)}. Options: xLabel, yLabel, width, height, equal (same mm per
 * pixel on both axes), title. Returns the SVG element; its data-x-range and data-y-range
 * say the view shown.
 */
export function plot(container, series, options = {}) {
  const width = options.width || 560;
  const height = options.height || 320;
  const inner = { w: width - MARGIN.left - MARGIN.right, h: height - MARGIN.top - MARGIN.bottom };
  const drawn = series.filter((s) => s.points.length > 0);
  let xr = padded(extent(drawn, 0), 0.05);
  let yr = padded(extent(drawn, 1), 0.08);
  if (options.equal) {
    // Widen the narrower range so one mm is as long on x as on y.
    const scale = Math.max((xr[1] - xr[0]) / inner.w, (yr[1] - yr[0]) / inner.h);
    const cx = (xr[0] + xr[1]) / 2;
    const cy = (yr[0] + yr[1]) / 2;
    xr = [cx - (scale * inner.w) / 2, cx + (scale * inner.w) / 2];
    yr = [cy - (scale * inner.h) / 2, cy + (scale * inner.h) / 2];
  }
  const home = { xr: [...xr], yr: [...yr] };
  const view = { xr, yr };
  const root = svg("svg", {
    viewBox: `0 0 ${width} ${height}`, class: "plot", role: "img",
    "aria-label": options.title || options.yLabel || "plot",
  });
  const clipId = `clip-${Math.random().toString(36).slice(2)}`;
  const sx = (x) => MARGIN.left + ((x - view.xr[0]) / (view.xr[1] - view.xr[0])) * inner.w;
  const sy = (y) => MARGIN.top + inner.h - ((y - view.yr[0]) / (view.yr[1] - view.yr[0])) * inner.h;

  function draw() {
    root.replaceChildren();
    root.dataset.xRange = view.xr.map((v) => v.toFixed(3)).join(",");
    root.dataset.yRange = view.yr.map((v) => v.toFixed(3)).join(",");
    const grid = svg("g", { class: "grid" });
    const xt = niceTicks(view.xr[0], view.xr[1]);
    for (const t of xt.ticks) {
      grid.append(svg("line", { x1: sx(t), x2: sx(t), y1: MARGIN.top, y2: MARGIN.top + inner.h }));
      root.append(svg("text", { x: sx(t), y: height - MARGIN.bottom + 16, class: "tick",
        "text-anchor": "middle" }, tickLabel(t, xt.step)));
    }
    const yt = niceTicks(view.yr[0], view.yr[1], 5);
    for (const t of yt.ticks) {
      grid.append(svg("line", { x1: MARGIN.left, x2: MARGIN.left + inner.w, y1: sy(t), y2: sy(t) }));
      root.append(svg("text", { x: MARGIN.left - 6, y: sy(t) + 4, class: "tick",
        "text-anchor": "end" }, tickLabel(t, yt.step)));
    }
    root.prepend(grid);
    root.append(svg("rect", { x: MARGIN.left, y: MARGIN.top, width: inner.w, height: inner.h,
      class: "frame" }));
    if (options.xLabel) {
      root.append(svg("text", { x: MARGIN.left + inner.w / 2, y: height - 6, class: "axis-label",
        "text-anchor": "middle" }, options.xLabel));
    }
    if (options.yLabel) {
      root.append(svg("text", { x: 14, y: MARGIN.top + inner.h / 2, class: "axis-label",
        "text-anchor": "middle", transform: `rotate(-90 14 ${MARGIN.top + inner.h / 2})` },
      options.yLabel));
    }
    const defs = svg("defs");
    const clip = svg("clipPath", { id: clipId });
    clip.append(svg("rect", { x: MARGIN.left, y: MARGIN.top, width: inner.w, height: inner.h }));
    defs.append(clip);
    root.append(defs);
    const layer = svg("g", { "clip-path": `url(#${clipId})` });
    for (const s of drawn) {
      const g = svg("g", { class: "series", "data-series": s.name });
      const finite = s.points.filter((p) => Number.isFinite(p[0]) && Number.isFinite(p[1]));
      if (s.line !== false && finite.length > 1) {
        const d = finite.map((p, i) => `${i ? "L" : "M"}${sx(p[0]).toFixed(2)},${sy(p[1]).toFixed(2)}`);
        g.append(svg("path", { d: d.join(""), fill: "none", stroke: s.color,
          "stroke-width": s.width || 2, "stroke-dasharray": s.dash || "none" }));
      }
      const marker = s.marker || (s.line === false ? "circle" : "none");
      for (const p of marker === "none" ? [] : finite) {
        const x = sx(p[0]);
        const y = sy(p[1]);
        if (marker === "cross") {
          g.append(svg("path", { d: `M${x - 5},${y - 5}L${x + 5},${y + 5}M${x - 5},${y + 5}L${x + 5},${y - 5}`,
            stroke: s.color, "stroke-width": 2.5 }));
        } else {
          g.append(svg("circle", { cx: x, cy: y, r: s.radius || 3.5, fill: s.color }));
        }
      }
      layer.append(g);
    }
    root.append(layer);
    root.append(highlight);
  }

  // ----------------------------------------------------------------- exploring
  const highlight = svg("circle", { r: 6, class: "hover-mark", visibility: "hidden" });
  const tooltip = document.createElement("div");
  tooltip.className = "plot-tooltip";
  tooltip.hidden = true;

  function toData(event) {
    const box = root.getBoundingClientRect();
    const px = ((event.clientX - box.left) / box.width) * width;
    const py = ((event.clientY - box.top) / box.height) * height;
    return {
      px, py,
      x: view.xr[0] + ((px - MARGIN.left) / inner.w) * (view.xr[1] - view.xr[0]),
      y: view.yr[0] + ((MARGIN.top + inner.h - py) / inner.h) * (view.yr[1] - view.yr[0]),
    };
  }

  function zoom(factor, cx, cy) {
    view.xr = view.xr.map((v) => cx + (v - cx) * factor);
    view.yr = view.yr.map((v) => cy + (v - cy) * factor);
    hideHover();
    draw();
  }

  function hideHover() {
    tooltip.hidden = true;
    highlight.setAttribute("visibility", "hidden");
  }

  function hover(event) {
    const at = toData(event);
    let best = null;
    for (const s of drawn) {
      for (const p of s.points) {
        if (!Number.isFinite(p[0]) || !Number.isFinite(p[1])) continue;
        const d = Math.hypot(sx(p[0]) - at.px, sy(p[1]) - at.py);
        if (d <= HOVER_PX && (!best || d < best.d)) best = { d, s, p };
      }
    }
    if (!best) {
      hideHover();
      return;
    }
    const [x, y] = best.p;
    tooltip.textContent = `${best.s.name}: ${options.xLabel || "x"} ${fmtValue(x, view.xr[1] - view.xr[0])}, `
      + `${options.yLabel || "y"} ${fmtValue(y, view.yr[1] - view.yr[0])}`;
    tooltip.hidden = false;
    const box = root.getBoundingClientRect();
    tooltip.style.left = `${(sx(x) / width) * box.width + 10}px`;
    tooltip.style.top = `${(sy(y) / height) * box.height - 28}px`;
    highlight.setAttribute("cx", sx(x));
    highlight.setAttribute("cy", sy(y));
    highlight.setAttribute("stroke", best.s.color);
    highlight.setAttribute("visibility", "visible");
  }

  let drag = null;
  root.addEventListener("wheel", (event) => {
    event.preventDefault();
    const at = toData(event);
    zoom(event.deltaY < 0 ? 1 / ZOOM_STEP : ZOOM_STEP, at.x, at.y);
  }, { passive: false });
  root.addEventListener("pointerdown", (event) => {
    drag = { start: toData(event), xr: [...view.xr], yr: [...view.yr], moved: false };
    root.setPointerCapture?.(event.pointerId);
  });
  root.addEventListener("pointermove", (event) => {
    if (!drag) {
      hover(event);
      return;
    }
    const box = root.getBoundingClientRect();
    const px = ((event.clientX - box.left) / box.width) * width;
    const py = ((event.clientY - box.top) / box.height) * height;
    const dx = ((px - drag.start.px) / inner.w) * (drag.xr[1] - drag.xr[0]);
    const dy = ((py - drag.start.py) / inner.h) * (drag.yr[1] - drag.yr[0]);
    if (Math.abs(px - drag.start.px) + Math.abs(py - drag.start.py) < 2 && !drag.moved) return;
    drag.moved = true;
    view.xr = drag.xr.map((v) => v - dx);
    view.yr = drag.yr.map((v) => v + dy);
    hideHover();
    draw();
  });
  const endDrag = () => { drag = null; };
  root.addEventListener("pointerup", endDrag);
  root.addEventListener("pointercancel", endDrag);
  root.addEventListener("pointerleave", hideHover);
  const reset = () => {
    view.xr = [...home.xr];
    view.yr = [...home.yr];
    hideHover();
    draw();
  };
  root.addEventListener("dblclick", reset);

  const tools = document.createElement("div");
  tools.className = "plot-tools";
  const centre = () => [(view.xr[0] + view.xr[1]) / 2, (view.yr[0] + view.yr[1]) / 2];
  for (const [label, title, action] of [
    ["+", "zoom in", () => zoom(1 / ZOOM_STEP, ...centre())],
    ["\u2212", "zoom out", () => zoom(ZOOM_STEP, ...centre())],
    ["reset", "show everything (or double-click the plot)", reset],
  ]) {
    const button = document.createElement("button");
    button.type = "button";
    button.textContent = label;
    button.title = title;
    button.setAttribute("aria-label", title);
    button.addEventListener("click", action);
    tools.append(button);
  }

  draw();
  const legend = document.createElement("div");
  legend.className = "legend";
  for (const s of series) {
    const item = document.createElement("span");
    // The swatch shows the series' dash pattern, so commanded and measured tell apart.
    const swatch = svg("svg", { width: 22, height: 8, class: "swatch" });
    swatch.append(svg("line", { x1: 1, y1: 4, x2: 21, y2: 4, stroke: s.color, "stroke-width": 3,
      "stroke-dasharray": s.dash ? "5 3" : "none" }));
    item.append(swatch, document.createTextNode(s.points.length ? s.name : `${s.name} (none)`));
    legend.append(item);
  }
  const frame = document.createElement("div");
  frame.className = "plot-frame";
  frame.append(root, tooltip);
  container.replaceChildren(tools, frame, legend);
  return root;
}

/** A short heading arrow for a pose: [[x, y], [x + L cos, y + L sin]] (theta in degrees). */
export function headingSegment(pose, lengthMm = 6) {
  if (!pose || pose.theta_deg === null || pose.theta_deg === undefined) return [];
  const th = (pose.theta_deg * Math.PI) / 180;
  return [[pose.x_mm, pose.y_mm],
    [pose.x_mm + lengthMm * Math.cos(th), pose.y_mm + lengthMm * Math.sin(th)]];
}
