// rigd dashboard, campaigns page: the list, and the form that starts a campaign (the keys of the
// campaign TOML, or the TOML itself).
"use strict";

(function () {
  const FIELD_INPUTS = {
    name: "nc-name",
    treatments: "nc-treatments",
    replicates: "nc-replicates",
    order: "nc-order",
    seed: "nc-seed",
    twin: "nc-twin",
    toml: "nc-toml",
  };

  async function load() {
    try {
      const list = await Rig.api("/api/campaigns");
      const rows = list.map(function (c) {
        const link = Rig.el("a", { href: "/campaigns/" + c.id, text: String(c.id) });
        return Rig.el(
          "tr",
          { "data-campaign-id": c.id, "data-status": c.status },
          Rig.el("td", {}, link),
          Rig.el("td", {}, Rig.el("a", { href: "/campaigns/" + c.id, text: c.name })),
          Rig.el("td", { class: "status", text: c.status }),
          Rig.el("td", { text: c.completed + " / " + c.planned }),
          Rig.el("td", { text: String(c.valid) }),
          Rig.el("td", { text: String(c.flagged) }),
          Rig.el("td", { text: c.eta_s === null ? "–" : Rig.duration(c.eta_s) })
        );
      });
      document.querySelector("#campaigns-table tbody").replaceChildren(...rows);
    } catch (e) {
      Rig.fail(e);
    }
  }

  function body() {
    const twin = document.getElementById("nc-twin").checked;
    const toml = document.getElementById("nc-toml").value;
    if (toml.trim()) return { toml: toml, twin: twin };
    const b = {};
    const name = document.getElementById("nc-name").value.trim();
    if (name) b.name = name;
    const treatments = document
      .getElementById("nc-treatments")
      .value.split(",")
      .map(function (t) {
        return t.trim();
      })
      .filter(function (t) {
        return t.length > 0;
      });
    if (treatments.length) b.treatments = treatments;
    const reps = document.getElementById("nc-replicates").value.trim();
    if (reps) b.replicates = Number(reps);
    const order = document.getElementById("nc-order").value;
    if (order) b.order = order;
    const seed = document.getElementById("nc-seed").value.trim();
    if (seed) {
      const n = Number(seed);
      if (!Number.isSafeInteger(n)) throw Object.assign(new Error("seed: give it in the TOML (too large for the page)"), { field: "seed" });
      b.seed = n;
    }
    if (twin) b.twin = true;
    return b;
  }

  function markField(field) {
    Object.keys(FIELD_INPUTS).forEach(function (k) {
      document.getElementById(FIELD_INPUTS[k]).removeAttribute("aria-invalid");
    });
    if (!field) return;
    const key = String(field).split(/[.[]/)[0];
    const id = FIELD_INPUTS[key] || (document.getElementById("nc-toml").value.trim() ? "nc-toml" : null);
    if (id) document.getElementById(id).setAttribute("aria-invalid", "true");
  }

  document.addEventListener("DOMContentLoaded", function () {
    document.getElementById("new-campaign").addEventListener("submit", async function (ev) {
      ev.preventDefault();
      const button = document.getElementById("nc-start");
      button.disabled = true;
      try {
        const created = await Rig.api("/api/campaigns", { method: "POST", body: body() });
        markField(null);
        Rig.message("campaign " + created.id + " started", "ok");
        window.location.assign("/campaigns/" + created.id);
      } catch (e) {
        markField(e.field);
        Rig.fail(e);
      } finally {
        button.disabled = false;
      }
    });
    document.addEventListener("rig-refresh", load);
    load();
    setInterval(load, 5000);
  });
})();
