// dentnav station: the procedure walked from the page (issue 15 §2).
// Sends the operator events of navigation/procedure/events.py as JSON ({type: ClassName, ...},
// navigation/station/operator_events.py) over the station's WebSocket, and shows the
// server's "procedure" messages (navigation/station/procedure.py): the steps, the activity's
// live figures (poses, residual RMS, jitter) and each done step's figures, all as DOM text.
"use strict";

const P = { last: null, errors: [], built: false, ws: null };
window.dentnavProcedure = P;
const $p = (id) => document.getElementById(id);
const f = (v, d = 2) => (v === null || v === undefined ? "—" : Number(v).toFixed(d));

function h(tag, attrs = {}, text) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text !== undefined) e.textContent = text;
  return e;
}

function send(event) {
  const ws = P.ws; // the socket that delivered the last message (station.js reconnects)
  if (!ws || ws.readyState !== WebSocket.OPEN) {
    $p("proc-error").textContent = `${event.type}: not sent (no link)`;
    return;
  }
  $p("proc-error").textContent = "";
  ws.send(JSON.stringify(event));
}

function button(id, label, event) {
  const b = h("button", { id, type: "button" }, label);
  b.addEventListener("click", () => send(typeof event === "function" ? event() : event));
  return b;
}

function row(parent, title, ...children) {
  const box = h("div", { class: "pstep" });
  box.appendChild(h("div", { class: "ptitle" }, title));
  for (const c of children) box.appendChild(c);
  parent.appendChild(box);
  return box;
}

function figure(id, label, unit = "") {
  const s = h("span", { class: "pfig" });
  s.appendChild(document.createTextNode(`${label} `));
  s.appendChild(h("b", { id }, "—"));
  if (unit) s.appendChild(document.createTextNode(` ${unit}`));
  return s;
}

function build(msg) {
  const root = $p("procedure");
  root.textContent = "";
  root.appendChild(h("h2", {}, "Procedure"));
  const list = h("ol", { id: "proc-steps" });
  for (const s of msg.steps) list.appendChild(h("li", { "data-step": s.id }, ""));
  root.appendChild(list);
  root.appendChild(h("div", { id: "proc-waiting", class: "small" }, ""));
  root.appendChild(h("div", { id: "proc-refused", class: "perr" }, ""));
  root.appendChild(h("div", { id: "proc-error", class: "perr", role: "alert" }, ""));

  const pid = h("input", { id: "pt-id", placeholder: "patient id", autocomplete: "off" });
  const pname = h("input", { id: "pt-name", placeholder: "name", autocomplete: "off" });
  const birth = h("input", { id: "pt-birth", type: "date", title: "birth date" });
  const sex = h("select", { id: "pt-sex" });
  for (const v of ["U", "F", "M", "O"]) sex.appendChild(h("option", { value: v }, v));
  const mount = h("input", { id: "pt-mount", value: "stent clamp" });
  row(root, "1–2 patient marker and patient information", mount,
    button("btn-install", "Marker installed", () => ({ type: "InstallPatientMarker",
      mount: mount.value })),
    pid, pname, birth, sex,
    button("btn-patient", "Enter patient", () => {
      const patient = { patient_id: pid.value, sex: sex.value }; // only what is filled in
      if (pname.value) patient.name = pname.value;
      if (birth.value) patient.birth_date = birth.value; // YYYY-MM-DD
      return { type: "EnterPatient", patient };
    }));

  row(root, "3–5 marker check",
    button("btn-rec-patient", "Patient marker", { type: "RecogniseMarker", role: "patient" }),
    button("btn-rec-digitizer", "Digitizer", { type: "RecogniseMarker", role: "digitizer" }),
    button("btn-rec-tool", "Handpiece", { type: "RecogniseMarker", role: "tool" }),
    figure("rec-live", "ok in a row"));

  row(root, "6–7 pivot calibration",
    button("btn-pivot-digitizer", "Pivot digitizer", { type: "StartPivot", role: "digitizer" }),
    button("btn-pivot-tool", "Pivot handpiece", { type: "StartPivot", role: "tool" }),
    button("btn-pivot-finish", "Finish pivot", { type: "FinishPivot" }),
    button("btn-spin-start", "Start sleeve spin", { type: "StartSpin" }),
    button("btn-spin-finish", "Finish spin", { type: "FinishSpin" }),
    h("br"),
    figure("pivot-poses", "poses"), figure("pivot-rms", "residual RMS", "mm"),
    figure("pivot-spread", "spread", "°"), figure("pivot-attempt", "attempt"),
    h("br"),
    figure("pivot-result-digitizer", "digitizer"), figure("pivot-result-tool", "handpiece"));

  const plms = [];
  for (const name of msg.plan.fiducials) {
    plms.push(button(`btn-plm-${name}`, `Capture ${name}`, { type: "CapturePLM", name }));
  }
  const results = h("div", { id: "plm-results", class: "small" });
  for (const name of msg.plan.fiducials) {
    results.appendChild(figure(`plm-result-${name}`, name, "mm jitter"));
  }
  row(root, `8–${7 + msg.plan.fiducials.length} digitization`, ...plms, h("br"),
    figure("plm-window", "window", "frames"), figure("plm-jitter", "jitter", "mm"), results);

  row(root, "registration",
    button("btn-register", "Accept registration", { type: "AcceptRegistration" }),
    figure("reg-fre", "FRE", "mm"), figure("reg-tre-entry", "predicted TRE entry", "mm"),
    figure("reg-tre-apex", "apex", "mm"));

  row(root, "plan", h("div", { id: "plan-summary", class: "small" }, ""));
  row(root, "navigation", h("div", { id: "nav-ready" }, ""),
    button("btn-cancel", "Cancel activity", { type: "Cancel" }));
  root.hidden = false;
  P.built = true;
}

function show(msg) {
  if (!P.built) build(msg);
  P.last = msg;
  for (const s of msg.steps) {
    const li = document.querySelector(`#proc-steps li[data-step="${s.id}"]`);
    const now = msg.active === s.id ? " ◀ in progress" : msg.next === s.id ? " ◀ next" : "";
    li.textContent = `${s.title}: ${s.state}${now}`;
    li.className = `${s.state}${now ? " current" : ""}`;
  }
  $p("proc-waiting").textContent = `waiting for: ${msg.waiting}`;
  $p("proc-refused").textContent = msg.refused ? `refused: ${msg.refused}` +
    (msg.redo ? ` — redo ${msg.redo}` : "") : "";
  const live = msg.live || {};
  if (live.kind === "recognition") $p("rec-live").textContent = `${live.ok_in_a_row} / ${live.need}`;
  else if (msg.done && msg.done.startsWith("recognise_")) {
    $p("rec-live").textContent = `${msg.results[msg.done].marker} recognised`;
  }
  if (live.kind === "pivot" || live.kind === "spin") {
    $p("pivot-poses").textContent = String(live.poses);
    $p("pivot-rms").textContent = f(live.rms_mm, 3);
    $p("pivot-spread").textContent = f(live.spread_deg, 1);
    $p("pivot-attempt").textContent = `${live.attempt} (${live.kind})`;
  }
  if (live.kind === "digitization") {
    $p("plm-window").textContent = `${live.window_frames} / ${live.window}`;
    $p("plm-jitter").textContent = f(live.jitter_mm, 3);
  }
  const r = msg.results;
  for (const [id, step] of [["digitizer", "calibrate_digitizer_tip"], ["tool", "calibrate_handpiece_tip"]]) {
    const c = r[step];
    $p(`pivot-result-${id}`).textContent = c ? `RMS ${f(c.rms_mm, 3)} mm, ${c.verdict}, ${c.n_poses} poses` : "—";
  }
  msg.plan.fiducials.forEach((name, i) => {
    const d = r[`digitize_plm${i + 1}`];
    $p(`plm-result-${name}`).textContent = d ? f(d.jitter_rms_mm, 3) : "—";
  });
  const reg = r.registration;
  $p("reg-fre").textContent = reg ? f(reg.fre_mm, 3) : "—";
  $p("reg-tre-entry").textContent = reg ? f(reg.tre_entry_mm, 3) : "—";
  $p("reg-tre-apex").textContent = reg ? f(reg.tre_apex_mm, 3) : "—";
  const p = msg.plan;
  $p("plan-summary").textContent = `site ${p.site} · Ø ${f(p.diameter_mm, 1)} × ${f(p.length_mm, 1)} mm` +
    ` · drill depth ${f(p.drill_depth_mm, 1)} mm · entry [${p.entry_mm.map((v) => f(v, 1)).join(", ")}]` +
    ` · apex [${p.apex_mm.map((v) => f(v, 1)).join(", ")}] mm (CT)`;
  $p("nav-ready").textContent = msg.complete ? "navigation: ready (registration and calibrations done)"
    : "navigation: after the registration and both tip calibrations";
}

function onError(msg) {
  P.errors.push(msg);
  $p("proc-error").textContent = `${msg.event}: ${msg.error}`;
}

// station.js hands this every message it does not handle itself
window.dentnavStation.onMessage = (msg, ws) => {
  P.ws = ws;
  if (msg.type === "procedure") { show(msg); return true; }
  if (msg.type === "procedure_error") { onError(msg); return true; }
  return false;
};
