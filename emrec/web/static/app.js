// emrec web GUI: the four views of the thesis's section 5.3 on emrec's REST API.
// Plain JavaScript, no build step. Everything from the server is shown with textContent.
"use strict";

// Names of the emotion stages (emrec/emotion.py) for the overview.
const STAGE_NAMES = { thesis: "the thesis's third SVM", fusion: "fusion of the ROI SVMs", single: "single-phase classifier" };

(() => {
  const $ = (id) => document.getElementById(id);
  const SVG = "http://www.w3.org/2000/svg";
  const EMOTION_COLOURS = {
    happy: "#e6a700", surprised: "#7b3fc4", sad: "#2a62c9", fearful: "#0f8b8d",
    angry: "#c62828", disgusted: "#5b8c2a", neutral: "#6d6d6d",
  };
  const KINDS = { distances: "distance parameters", angles: "angle parameters" };
  const AU_KIND_NAMES = { distances: "by distance parameters", angles: "by angle parameters",
                          regional: "by the region's appearance (regional stage)" };
  // What an evaluation reports, in this order: the thesis's two answers (its Evaluation view),
  // then the stages beyond the thesis the model has; each with its ROC mark.
  const EVALUATED = { ...KINDS, fusion: STAGE_NAMES.fusion, single: STAGE_NAMES.single };
  const ROC_MARKS = { distances: "circle", angles: "square", fusion: "diamond", single: "triangle" };
  const POLL_MS = 400;

  let config = null;
  const state = { file: null, path: null, imageUrl: null, last: null };

  // ------------------------------------------------------------------ helpers

  function el(tag, attrs = {}, ...children) {
    const node = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs)) {
      if (k === "class") node.className = v; else node.setAttribute(k, v);
    }
    for (const c of children) node.append(c instanceof Node ? c : document.createTextNode(String(c)));
    return node;
  }

  function svg(tag, attrs = {}, text) {
    const node = document.createElementNS(SVG, tag);
    for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
    if (text !== undefined) node.textContent = text;
    return node;
  }

  function show(node, visible = true) { node.hidden = !visible; }

  function setStatus(text, bad = false) {
    const s = $("status");
    s.textContent = text;
    s.classList.toggle("bad", bad);
  }

  function showError(id, error) {
    const node = $(id);
    if (!error) { node.textContent = ""; show(node, false); return; }
    node.textContent = error.message || String(error);
    show(node, true);
    setStatus(node.textContent, true);
  }

  // The API answers errors as {"detail": "in words", ...}; this turns any failure into words.
  class ApiError extends Error {
    constructor(message, status, body) { super(message); this.status = status; this.body = body; }
  }

  async function api(method, url, body) {
    const init = { method, headers: { Accept: "application/json" } };
    if (body instanceof FormData) init.body = body;
    else if (body !== undefined) {
      init.body = JSON.stringify(body);
      init.headers["Content-Type"] = "application/json";
    }
    let response;
    try {
      response = await fetch(url, init);
    } catch (e) {
      throw new ApiError(`the server can't be reached (${e.message}); is 'emrec serve' still running?`, 0, null);
    }
    const type = response.headers.get("content-type") || "";
    const data = type.includes("json") ? await response.json().catch(() => null) : null;
    if (!response.ok) {
      let detail = data && data.detail;
      if (Array.isArray(detail)) detail = detail.map((d) => d.msg || JSON.stringify(d)).join("; ");
      throw new ApiError(detail || `${response.status} ${response.statusText}`, response.status, data);
    }
    return data;
  }

  async function fetchImage(url) {
    const response = await fetch(url);
    if (!response.ok) {
      const data = await response.json().catch(() => null);
      throw new ApiError((data && data.detail) || `${response.status} ${response.statusText}`, response.status, data);
    }
    return URL.createObjectURL(await response.blob());
  }

  const percent = (x) => `${(100 * x).toFixed(2)} %`;
  const seconds = (s) => (s < 10 ? `${s.toFixed(2)} s` : `${s.toFixed(1)} s`);

  // ------------------------------------------------------------------ tabs

  const TABS = ["overview", "detailed", "training", "evaluation"];

  function selectTab(name) {
    for (const t of TABS) {
      $(`tab-${t}`).setAttribute("aria-selected", String(t === name));
      show($(`view-${t}`), t === name);
    }
    if (location.hash !== `#${name}`) history.replaceState(null, "", `#${name}`);
  }

  for (const t of TABS) $(`tab-${t}`).addEventListener("click", () => selectTab(t));

  // ------------------------------------------------------------------ 1. overview

  function setImage(url, name) {
    if (state.imageUrl && state.imageUrl.startsWith("blob:")) URL.revokeObjectURL(state.imageUrl);
    state.imageUrl = url;
    const img = $("input-image");
    img.src = url;
    $("overlay").replaceChildren();
    $("drop-zone").dataset.empty = "false";
    $("image-name").textContent = name;
    show($("overview-result"), false);
    showError("overview-error", null);
    $("start-afers").disabled = false;
  }

  function chooseFile(file) {
    if (!file) return;
    if (config && file.size > config.max_upload_bytes) {
      showError("overview-error", new Error(
        `${file.name} is ${(file.size / 1048576).toFixed(1)} MiB; the server accepts up to ${(config.max_upload_bytes / 1048576).toFixed(0)} MiB`));
      return;
    }
    state.file = file;
    state.path = null;
    setImage(URL.createObjectURL(file), `${file.name} (${(file.size / 1024).toFixed(0)} KiB, uploaded)`);
    setStatus(`Loaded ${file.name}. Click "Start AFERS" to recognise the emotion.`);
  }

  $("file-input").addEventListener("change", (e) => chooseFile(e.target.files[0]));

  const zone = $("drop-zone");
  zone.addEventListener("dragover", (e) => { e.preventDefault(); zone.classList.add("dragging"); });
  zone.addEventListener("dragleave", () => zone.classList.remove("dragging"));
  zone.addEventListener("drop", (e) => {
    e.preventDefault();
    zone.classList.remove("dragging");
    const file = e.dataTransfer.files[0];
    if (file) chooseFile(file);
  });

  async function loadServerImage() {
    const path = $("image-path").value.trim();
    showError("overview-error", null);
    if (!path) { showError("overview-error", new Error("Enter the path of an image inside a data root.")); return; }
    try {
      const url = await fetchImage(`api/images?path=${encodeURIComponent(path)}`);
      state.file = null;
      state.path = path;
      setImage(url, `${path} (on the server)`);
      setStatus(`Loaded ${path}. Click "Start AFERS" to recognise the emotion.`);
    } catch (e) {
      showError("overview-error", e);
    }
  }

  $("image-load").addEventListener("click", loadServerImage);
  $("image-path").addEventListener("keydown", (e) => { if (e.key === "Enter") loadServerImage(); });

  $("sample-load").addEventListener("click", async () => {
    try {
      const response = await fetch("api/sample");
      if (!response.ok) throw new ApiError(`the sample image: ${response.status}`, response.status);
      const blob = await response.blob();
      chooseFile(new File([blob], "sample_london_happy.jpg", { type: blob.type || "image/jpeg" }));
    } catch (e) {
      showError("overview-error", e);
    }
  });

  function drawOverlay(result) {
    const overlay = $("overlay");
    overlay.replaceChildren();
    const [w, h] = result.image_size;
    overlay.setAttribute("viewBox", `0 0 ${w} ${h}`);
    overlay.setAttribute("preserveAspectRatio", "none");
    const stroke = Math.max(1.5, w / 300);
    // The other faces first, as blue boxes (their emotion or error in a tooltip); the closest
    // face (Algorithm 2), the one whose emotion is shown, over them with its chin extension and points.
    for (const [i, face] of (result.faces || []).entries()) {
      if (i === 0) continue;
      const [fx, fy, fw, fh] = face.face.box;
      const rect = svg("rect", { class: face.error ? "other-face failed" : "other-face", x: fx, y: fy,
                                 width: fw, height: fh, "stroke-width": stroke });
      const byFallback = face.face.detector === "blazeface" ? "; found by the fallback detector" : "";
      rect.append(svg("title", {}, (face.error ? `face ${i}: ${face.error.step} failed: ${face.error.reason}`
                                               : `face ${i}: ${face.emotion} (${STAGE_NAMES[result.emotion_stage] || result.emotion_stage})`) +
                                   byFallback));
      overlay.append(rect);
    }
    const [ex, ey, ew, eh] = result.face.extended_box;
    const [bx, by, bw, bh] = result.face.box;
    overlay.append(svg("rect", { class: "extended", x: ex, y: ey, width: ew, height: eh, "stroke-width": stroke }));
    overlay.append(svg("rect", { class: "box", x: bx, y: by, width: bw, height: bh, "stroke-width": stroke * 1.6 }));
    const r = Math.max(2.5, w / 170);
    for (const [id, [x, y]] of Object.entries(result.points)) {
      const dot = svg("circle", { class: "point", cx: x, cy: y, r, "stroke-width": r / 3 });
      dot.append(svg("title", {}, `feature point ${id}`));
      overlay.append(dot);
    }
  }

  $("start-afers").addEventListener("click", async () => {
    const button = $("start-afers");
    button.disabled = true;
    showError("overview-error", null);
    setStatus("Recognising…");
    const t0 = performance.now();
    try {
      let result;
      // The smallest face searched: this request's, where one is chosen, else the server's.
      const minFace = $("min-face").value;
      const query = "?steps=true" + (minFace ? `&min_face=${encodeURIComponent(minFace)}` : "") +
                    `&both_detectors=${$("both-detectors").checked}`;
      if (state.file) {
        const form = new FormData();
        form.append("image", state.file, state.file.name);
        result = await api("POST", `api/recognitions${query}`, form);
      } else if (state.path) {
        result = await api("POST", `api/recognitions/by-path${query}`, { path: state.path });
      } else {
        throw new Error("Load an image first.");
      }
      const roundTrip = performance.now() - t0;
      state.last = result;
      // The model's emotion stage, then the thesis's two answers (its overview view).
      $("emotion").textContent = result.emotion;
      $("emotion-label").textContent = `Emotion (${STAGE_NAMES[result.emotion_stage] || result.emotion_stage})`;
      $("emotion-distances").textContent = (result.emotions && result.emotions.distances) || result.emotion;
      $("emotion-angles").textContent = result.emotion_by_angles;
      // How sure: the stage's probability of each emotion (for persons it was not trained on),
      // largest first, where the stage gives them (not the thesis's: its SVM votes).
      const probabilities = result.probabilities;
      show($("probabilities-figure"), Boolean(probabilities));
      if (probabilities) {
        $("probabilities").replaceChildren(...Object.entries(probabilities)
          .sort((a, b) => b[1] - a[1])
          .map(([emotion, p]) => {
            const fill = el("span", { class: "bar-fill" });
            fill.style.width = `${(100 * p).toFixed(1)}%`;  // the CSSOM: the page's CSP allows no style attributes
            return el("div", { class: "bar" }, el("span", { class: "bar-name" }, emotion),
                      el("span", { class: "bar-track" }, fill), el("span", { class: "bar-value" }, p.toFixed(2)));
          }));
      }
      // Why: the AUs the regional stage reads in each region, where the model has that stage.
      const regional = result.aus && result.aus.regional;
      show($("aus-figure"), Boolean(regional));
      if (regional) {
        // Each region's reading with its probability, where the model gives one.
        const sure = (roi) => (result.au_probabilities
          ? ` (${result.au_probabilities[roi][String(result.au_codes.regional[roi])].toFixed(2)})` : "");
        $("aus-regional").textContent = ["roi1", "roi2"]
          .map((roi) => (regional[roi].map(auName).join(", ") ||
                         (roi === "roi1" ? "brows and eyes relaxed" : "nose and mouth relaxed")) + sure(roi))
          .join("; ");
      }
      $("computation-time").textContent =
        `${result.timings_ms.total.toFixed(1)} ms (round trip ${roundTrip.toFixed(0)} ms)`;
      show($("overview-result"), true);
      drawOverlay(result);
      renderDetailed(result, null);
      const others = result.faces ? result.faces.length - 1 : 0;
      const byFallback = others ? result.faces.slice(1).filter((f) => f.face.detector === "blazeface").length : 0;
      setStatus(`Recognised ${result.emotion} (${STAGE_NAMES[result.emotion_stage] || result.emotion_stage}` +
                (result.confidence != null ? `, probability ${result.confidence.toFixed(2)}` : "") + "); " +
                `the thesis's SVMs: ${$("emotion-distances").textContent} (distance parameters), ` +
                `${result.emotion_by_angles} (angle parameters)` +
                (others ? ` of the closest face; ${others} more face${others > 1 ? "s" : ""} outlined in blue` +
                          (byFallback ? ` (${byFallback} found by the fallback detector).` : ".") : ".") +
                // A face only the fallback detector found may be occluded (docs/occlusion.md).
                (result.face.detector === "blazeface"
                  ? " The face was found by the fallback detector (BlazeFace): the Haar cascade saw no whole face." : ""));
    } catch (e) {
      show($("overview-result"), false);
      showError("overview-error", e);
      // A failed step still has the images of the steps before it, for the detailed view.
      if (e.body && e.body.step_images) renderDetailed(e.body, e.message);
    } finally {
      button.disabled = false;
    }
  });

  // ------------------------------------------------------------------ 2. detailed view

  /** "AU12 Lip corner puller": an Action Unit with its name (appendix A). */
  function auName(au) {
    return `AU${au} ${config.au_names[String(au)] || ""}`;
  }

  function renderDetailed(result, error) {
    show($("detailed-empty"), false);
    show($("detailed-content"), true);
    showError("detailed-error", error ? new Error(`${error} (the images of the steps reached are shown)`) : null);
    const tbody = $("au-table").querySelector("tbody");
    tbody.replaceChildren();
    show($("au-table"), Boolean(result.au_codes));
    if (result.au_codes) {
      // The thesis's ROI SVMs by each parameter type, then the regional stage where the model has it.
      const kinds = Object.keys(KINDS).concat(result.au_codes.regional ? ["regional"] : []);
      $("au-table").querySelector("thead").replaceChildren(el("tr", {},
        el("th", { scope: "col" }, "Region"),
        ...kinds.map((kind) => el("th", { scope: "col" }, AU_KIND_NAMES[kind])),
        el("th", { scope: "col" }, "wrinkles")));
      for (const [roi, label] of [["roi1", "ROI1 (brows, eyes)"], ["roi2", "ROI2 (nose, mouth)"]]) {
        const row = el("tr", {}, el("th", { scope: "row" }, label));
        for (const kind of kinds) {
          const code = result.au_codes[kind][roi];
          const aus = result.aus[kind][roi];
          const names = aus.length
            ? aus.map(auName).join(", ")
            : "no AU (relaxed face)";
          row.append(el("td", {}, el("span", { class: "code" }, `AU-code ${code}`), el("br"), el("span", { class: "aus" }, names)));
        }
        row.append(el("td", {}, result.wrinkles[roi] ? "present" : "none"));
        tbody.append(row);
      }
    }
    const grid = $("step-grid");
    grid.replaceChildren();
    for (const step of result.step_images || []) {
      const img = el("img", { src: step.url, alt: step.title, width: step.width, height: step.height, loading: "lazy" });
      grid.append(el("figure", { "data-step": step.name }, img, el("figcaption", {}, step.title)));
    }
  }

  // ------------------------------------------------------------------ 3./4. training, evaluation

  function renderDataset(node, summary) {
    node.replaceChildren();
    const where = summary.manifest || summary.root;
    node.append(el("p", {}, el("strong", {}, `${summary.n_images} labelled images`),
      ` found in ${where} (labels from ${summary.source}`
      + (summary.n_persons ? `, ${summary.n_persons} persons)` : ")")));
    const counts = el("ul", { class: "counts" });
    for (const [emotion, n] of Object.entries(summary.per_emotion)) {
      counts.append(el("li", { class: n ? "" : "zero" }, `${emotion} ${n}`));
    }
    node.append(counts);
    if (summary.missing_emotions.length) {
      node.append(el("p", { class: "muted" }, `No images of: ${summary.missing_emotions.join(", ")}.`));
    }
    if (summary.n_unlabelled) {
      const list = el("ul");
      for (const u of summary.unlabelled) list.append(el("li", {}, `${u.file}: ${u.reason}`));
      if (summary.n_unlabelled > summary.unlabelled.length) {
        list.append(el("li", {}, `… and ${summary.n_unlabelled - summary.unlabelled.length} more`));
      }
      node.append(el("details", {}, el("summary", {}, `${summary.n_unlabelled} files could not be labelled and are not used`), list));
    } else {
      node.append(el("p", { class: "muted" }, "Every image could be labelled."));
    }
    show(node, true);
  }

  function jobText(job) {
    const p = job.progress;
    if (job.state === "queued") return "waiting to start…";
    const count = p.total ? ` ${p.done} / ${p.total}` : "";
    const file = p.current ? `: ${p.current}` : "";
    return `${job.phase}${count}${file} (${seconds(job.elapsed)})`;
  }

  function makeJobView(kind, renderResult) {
    const pathInput = $(`${kind}-path`);
    const loadButton = $(`${kind}-load`);
    const startButton = $(`${kind}-start`);
    const bar = $(`${kind}-progress`);
    const status = $(`${kind}-status`);
    const errorId = `${kind}-error`;
    let loadedPath = null;

    pathInput.addEventListener("input", () => { startButton.disabled = pathInput.value.trim() !== loadedPath || jobRunning; });
    pathInput.addEventListener("keydown", (e) => { if (e.key === "Enter") load(); });

    async function load() {
      showError(errorId, null);
      const path = pathInput.value.trim();
      loadButton.disabled = true;
      setStatus(`Loading ${path}…`);
      try {
        const summary = await api("POST", "api/datasets/inspect", { path });
        renderDataset($(`${kind}-dataset`), summary);
        loadedPath = path;
        startButton.disabled = jobRunning || summary.n_images === 0;
        setStatus(`${summary.n_images} labelled images in ${summary.manifest || summary.root}.`);
      } catch (e) {
        show($(`${kind}-dataset`), false);
        loadedPath = null;
        startButton.disabled = true;
        showError(errorId, e);
      } finally {
        loadButton.disabled = false;
      }
    }

    function progress(job) {
      show($(`${kind}-job`), true);
      const total = job.progress.total || 1;
      bar.max = total;
      bar.value = job.state === "done" ? total : job.progress.done;
      status.textContent = jobText(job);
    }

    async function follow(job) {
      jobRunning = true;
      updateStartButtons();
      show($(`${kind}-result`), false);
      while (job.state === "queued" || job.state === "running") {
        progress(job);
        await new Promise((r) => setTimeout(r, POLL_MS));
        try {
          job = await api("GET", `api/jobs/${job.id}`);
        } catch (e) {
          showError(errorId, e);
          if (e.status === 404) break;
        }
      }
      progress(job);
      jobRunning = false;
      updateStartButtons();
      if (job.state === "done") {
        renderResult(job.result);
        show($(`${kind}-result`), true);
        setStatus(`${kind === "training" ? "Training" : "Evaluation"} finished: ${job.result.n_images} images in ${seconds(job.result.seconds)}.`);
        refreshModel();
      } else if (job.state === "failed") {
        showError(errorId, new Error(`${kind === "training" ? "Training" : "Evaluation"} failed: ${job.error}`));
      }
    }

    async function start() {
      showError(errorId, null);
      const body = { path: pathInput.value.trim() };
      if (kind === "training") {
        body.fixed = $("training-fixed").checked;
        body.grouped = $("training-grouped").checked;
        body.points = $("training-points").value;
        body.align = $("training-align").checked;
        body.emotion_stage = $("training-stage").value;
      }
      startButton.disabled = true;
      try {
        const job = await api("POST", `api/jobs/${kind}`, body);
        setStatus(`${kind === "training" ? "Training" : "Evaluation"} started; the other views stay usable.`);
        await follow(job);
      } catch (e) {
        showError(errorId, e);
        updateStartButtons();
      }
    }

    loadButton.addEventListener("click", load);
    startButton.addEventListener("click", start);
    return {
      follow,
      setDefault(path) { if (!pathInput.value) pathInput.value = path || ""; },
      canStart() { return loadedPath !== null && pathInput.value.trim() === loadedPath; },
      startButton,
    };
  }

  let jobRunning = false;
  const views = {};

  function updateStartButtons() {
    for (const v of Object.values(views)) v.startButton.disabled = jobRunning || !v.canStart();
  }

  views.training = makeJobView("training", (r) => {
    const node = $("training-result");
    node.replaceChildren();
    const figures = el("dl", { class: "figures" },
      el("div", {}, el("dt", {}, "Number of images trained"), el("dd", {}, r.n_images)),
      el("div", {}, el("dt", {}, "Computation time"), el("dd", {}, `${seconds(r.seconds)} (${(r.seconds / Math.max(r.n_images, 1)).toFixed(3)} s per image)`)),
      el("div", {}, el("dt", {}, "Images left out (a step failed)"), el("dd", {}, r.n_failed)),
      el("div", {}, el("dt", {}, "Feature points"), el("dd", { id: "trained-points" }, r.points + (r.align ? ", eyes levelled" : ""))),
      el("div", {}, el("dt", {}, "The model's answer"), el("dd", { id: "trained-stage" }, STAGE_NAMES[r.emotion_stage] || r.emotion_stage)));
    node.append(figures);
    node.append(el("p", { class: "muted" }, `The new model is in use, written to ${r.model_file}`
      + (r.previous_model_file ? `; the previous one was kept as ${r.previous_model_file}.` : ".")));
    if (r.failures.length) {
      const list = el("ul");
      for (const f of r.failures) list.append(el("li", {}, `${f.file}: ${f.step} failed: ${f.reason}`));
      node.append(el("details", {}, el("summary", {}, `${r.failures.length} images failed a pipeline step`), list));
    }
  });

  views.evaluation = makeJobView("evaluation", (r) => {
    const kinds = Object.keys(EVALUATED).filter((k) => r.evaluations[k]);
    const published = r.model && r.model.published;  // the evaluation whose answer is Result.emotion
    const label = (k) => EVALUATED[k] + (k === published ? " (the model's answer)" : "");
    $("evaluation-figures").replaceChildren(
      el("div", {}, el("dt", {}, "Number of images"), el("dd", {}, r.n_images)),
      el("div", {}, el("dt", {}, "Computation time"), el("dd", {}, seconds(r.seconds))),
      ...kinds.map((k) => el("div", {}, el("dt", {}, `Accuracy, ${label(k)}`), el("dd", { id: `accuracy-${k}` }, percent(r.accuracy[k])))),
      // The AU accuracy per ROI (the share of faces given their emotion's code of Table 5.3): the
      // thesis's ROI SVMs by each parameter type, and the regional stage where the model has it.
      ...Object.keys(AU_KIND_NAMES).filter((k) => r.roi_accuracy[k]).map((k) => el("div", {},
        el("dt", {}, `AU accuracy ROI1 / ROI2, ${AU_KIND_NAMES[k]}`),
        el("dd", { id: `au-accuracy-${k}` }, `${percent(r.roi_accuracy[k].roi1)} / ${percent(r.roi_accuracy[k].roi2)}`))),
      // How far the stages' probabilities mean what they say (expected calibration error, 0: exactly).
      ...kinds.filter((k) => r.calibration && r.calibration[k]).map((k) => el("div", {},
        el("dt", {}, `Probabilities, ${EVALUATED[k]}`),
        el("dd", { id: `calibration-${k}` }, `calibration error ${r.calibration[k].ece.toFixed(3)}; mean probability ` +
          `${r.calibration[k].mean_confidence.toFixed(2)} for ${percent(r.calibration[k].accuracy)} right`))));
    const matrices = $("confusion-matrices");
    matrices.replaceChildren();
    for (const k of kinds) matrices.append(confusionTable(r.evaluations[k], label(k)));
    drawRoc(r.roc_points, kinds);
    $("roc-key").replaceChildren(...kinds.flatMap((k, i) => [i ? ", " : "", el("span", { class: "roc-key" }, ROC_SYMBOLS[ROC_MARKS[k]]), ` ${EVALUATED[k]}`]));
  });

  function confusionTable(ev, label) {
    const table = el("table", { class: "data confusion", "data-kind": label });
    table.append(el("caption", {}, `Confusion matrix, ${label} (rows: true emotion, columns: recognised)`));
    const head = el("tr", {}, el("th", {}, ""));
    for (const c of ev.columns) head.append(el("th", { scope: "col" }, c));
    table.append(el("thead", {}, head));
    const body = el("tbody");
    ev.matrix.forEach((row, i) => {
      const total = row.reduce((a, b) => a + b, 0) || 1;
      const tr = el("tr", {}, el("th", { scope: "row" }, ev.classes[i]));
      row.forEach((n, j) => {
        const cls = j === i ? "diagonal" : (j === ev.classes.length && n > 0 ? "failed" : "");
        const td = el("td", { class: cls }, n);
        td.style.backgroundColor = `rgba(42, 98, 201, ${(0.55 * n / total).toFixed(3)})`;
        tr.append(td);
      });
      body.append(tr);
    });
    table.append(body);
    return table;
  }

  const ROC_SYMBOLS = { circle: "\u25CF", square: "\u25A1", diamond: "\u25C7", triangle: "\u25B2" };

  // One emotion's ROC point: a filled circle (distances), an open square (angles), an open
  // diamond (fusion) or a filled triangle (single), so that four stages stay apart in one plot.
  function rocMark(shape, x, y, colour) {
    const open = { fill: "none", stroke: colour, "stroke-width": 2, class: "roc-point" };
    if (shape === "circle") return svg("circle", { cx: x, cy: y, r: 5, fill: colour, class: "roc-point" });
    if (shape === "square") return svg("rect", { x: x - 4.5, y: y - 4.5, width: 9, height: 9, ...open });
    if (shape === "diamond") return svg("polygon", { points: `${x},${y - 6} ${x + 6},${y} ${x},${y + 6} ${x - 6},${y}`, ...open });
    return svg("polygon", { points: `${x},${y - 6} ${x + 6},${y + 4.5} ${x - 6},${y + 4.5}`, fill: colour, class: "roc-point" });
  }

  function drawRoc(points, kinds) {
    const roc = $("roc");
    roc.replaceChildren();
    const m = { l: 42, t: 14, r: 14, b: 40 };
    const size = 360 - m.l - m.r;  // the plot is square; the legend sits to its right
    const X = (fpr) => m.l + fpr * size;
    const Y = (tpr) => m.t + (1 - tpr) * (360 - m.t - m.b);
    for (let k = 0; k <= 10; k += 2) {
      const v = k / 10;
      roc.append(svg("line", { class: "grid", x1: X(v), y1: Y(0), x2: X(v), y2: Y(1) }));
      roc.append(svg("line", { class: "grid", x1: X(0), y1: Y(v), x2: X(1), y2: Y(v) }));
      roc.append(svg("text", { x: X(v), y: Y(0) + 14, "text-anchor": "middle" }, v.toFixed(1)));
      roc.append(svg("text", { x: X(0) - 6, y: Y(v) + 3, "text-anchor": "end" }, v.toFixed(1)));
    }
    roc.append(svg("line", { class: "chance", x1: X(0), y1: Y(0), x2: X(1), y2: Y(1) }));
    roc.append(svg("line", { class: "axis", x1: X(0), y1: Y(0), x2: X(1), y2: Y(0) }));
    roc.append(svg("line", { class: "axis", x1: X(0), y1: Y(0), x2: X(0), y2: Y(1) }));
    roc.append(svg("text", { class: "label", x: X(0.5), y: 352, "text-anchor": "middle" }, "false positive rate"));
    roc.append(svg("text", { class: "label", x: 12, y: Y(0.5), "text-anchor": "middle", transform: `rotate(-90 12 ${Y(0.5)})` }, "true positive rate"));
    for (const kind of kinds) {
      for (const [emotion, [fpr, tpr]] of Object.entries(points[kind] || {})) {
        const mark = rocMark(ROC_MARKS[kind], X(fpr), Y(tpr), EMOTION_COLOURS[emotion] || "#333");
        mark.append(svg("title", {}, `${emotion}, ${EVALUATED[kind]}: FPR ${fpr.toFixed(3)}, TPR ${tpr.toFixed(3)}`));
        roc.append(mark);
      }
    }
    let y = m.t + 10;
    for (const [emotion, colour] of Object.entries(EMOTION_COLOURS)) {
      roc.append(svg("circle", { cx: 372, cy: y - 3, r: 4, fill: colour }));
      roc.append(svg("text", { class: "label", x: 381, y }, emotion));
      y += 15;
    }
  }

  // ------------------------------------------------------------------ ROS inputs (appendix E.2)

  const ROS_POLL_MS = 1000;

  /** Where the emrec ROS node serves this page (its gui parameter): the newest image the node
   *  received, a path on emrec_path or a camera image, is shown in the Overview as it arrives,
   *  with the status line of the thesis's GUI ("Image path received via ROS message") and what
   *  the node published; "Start AFERS" then shows it in every view. */
  async function followRos() {
    let after = 0;
    for (;;) {
      try {
        const feed = await api("GET", `api/ros?after=${after}`);
        const newest = feed.events[feed.events.length - 1];
        if (newest) {
          after = newest.id;
          if ($("ros-follow").checked) await showRosEvent(newest);
        }
      } catch (e) { /* the node is restarting or gone: try again */ }
      await new Promise((resolve) => setTimeout(resolve, ROS_POLL_MS));
    }
  }

  async function showRosEvent(event) {
    const m = event.message;
    const what = m.input === "path" ? `Image path received via ROS message: ${m.source}`
                                    : `Camera image received via ROS message on ${m.source}`;
    const answer = m.ok ? `the node published ${m.emotion} on emrec`
                        : `the node could not recognise it (${m.error.step} failed: ${m.error.reason})`;
    if (event.image) {
      const response = await fetch(event.image);
      if (response.ok) {
        const blob = await response.blob();
        const name = m.input === "path" ? m.source.split("/").pop() : `ros_image_${event.id}.png`;
        state.file = new File([blob], name, { type: "image/png" });
        state.path = null;
        setImage(URL.createObjectURL(blob), `${name} (received via ROS)`);
      }
    }
    setStatus(`${what}; ${answer}.` + (event.image ? ' Click "Start AFERS" to see it in every view.' : ""), !m.ok);
  }

  // ------------------------------------------------------------------ start-up

  async function refreshModel() {
    try {
      const m = await api("GET", "api/model");
      const on = m.trained_on;
      $("model-info").textContent = !m.trained ? "no model yet: train one in the Training view"
        : `model: ${m.shipped_default ? "shipped default" : m.file}` + (on ? `, trained on ${on.n_images} images` : "");
    } catch (e) { /* the status line already tells */ }
  }

  async function init() {
    selectTab(TABS.includes(location.hash.slice(1)) ? location.hash.slice(1) : "overview");
    try {
      config = await api("GET", "api/config");
    } catch (e) {
      setStatus(`Can't read the server's configuration: ${e.message}`, true);
      return;
    }
    $("image-path").placeholder = config.data_roots.length
      ? `path inside ${config.data_roots.join(" or ")}` : "no data roots: start the server with --data-root DIR";
    views.training.setDefault(config.defaults.training);
    // Training makes a model like the one in use unless told otherwise (Service.training_defaults).
    const made = config.training_defaults;
    $("training-points").value = made.points;
    $("training-align").checked = made.align;
    $("training-stage").value = made.emotion_stage;
    views.evaluation.setDefault(config.defaults.evaluation);
    $("both-detectors").checked = Boolean(config.both_detectors);  // the server's (the ROS node's) until changed
    refreshModel();
    setStatus("Ready. Load an image and click \"Start AFERS\".");
    if (config.ros) {
      show($("ros-follow-label"), true);
      followRos();
    }
    // A job started before this page was (re)loaded: show its progress in its view.
    try {
      const jobs = await api("GET", "api/jobs");
      const running = jobs.find((j) => j.state === "queued" || j.state === "running");
      if (running) views[running.kind].follow(running);
    } catch (e) { /* not fatal */ }
  }

  init();
})();
