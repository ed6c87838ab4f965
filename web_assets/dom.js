// The page's small helpers: elements by id, elements built with text only, and tables whose
// rows are kept by id (a row stays the same DOM node across refreshes).

export const $ = (id) => document.getElementById(id);

// Every string from the server (names, ids, messages) goes into the page as text, never
// as HTML: el() builds elements, and its string children become text nodes.
export function el(tag, props = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(props)) {
    if (k.startsWith("data-")) e.setAttribute(k, v); else e[k] = v;
  }
  e.append(...children);
  return e;
}

export function say(id, text) { setText($(id), text || ""); }

// only writes what changed (no needless layout, and a selection in the text survives)
export function setText(node, text) { if (node.textContent !== text) node.textContent = text; }
export function setClass(node, name) { if (node.className !== name) node.className = name; }

// A select's options from `items` ([{value, text, title}]), rebuilt only when they changed;
// the chosen value is kept when it is still offered.
export function setOptions(select, items) {
  const same = select.options.length === items.length && items.every((it, i) => {
    const o = select.options[i];
    return o.value === it.value && o.text === it.text && o.title === (it.title || "");
  });
  if (same) return;
  const keep = select.value;
  select.replaceChildren(...items.map((it) => el("option", { value: it.value, title: it.title || "" }, it.text)));
  if (items.some((it) => it.value === keep)) select.value = keep;
}

// Make `select` show `value`, adding an option for a value it does not offer (a pace set
// through the API, say); never while the operator has it open.
export function showValue(select, value) {
  if (document.activeElement === select) return;
  if (![...select.options].some((o) => o.value === value)) select.append(el("option", { value }, value));
  if (select.value !== value) select.value = value;
}

// The rows of `tbody` follow `items`, keyed by `key(item)` (the row's data-id): a new id gets
// a row from `make(id, item)`, every row is updated in place by `fill(tr, item)` (which should
// write only what changed), rows of ids that are gone are removed, and a row is moved only
// when the order changed. So a row under the operator's pointer is never replaced.
export function syncRows(tbody, items, key, make, fill) {
  const wanted = new Set(items.map(key));
  for (const tr of [...tbody.rows]) if (!wanted.has(tr.dataset.id)) tr.remove();
  const have = new Map([...tbody.rows].map((tr) => [tr.dataset.id, tr]));
  let prev = null;
  for (const item of items) {
    const id = key(item);
    let tr = have.get(id);
    if (!tr) { tr = make(id, item); tr.dataset.id = id; }
    fill(tr, item);
    const at = prev ? prev.nextSibling : tbody.firstChild;
    if (tr !== at) tbody.insertBefore(tr, at);
    prev = tr;
  }
}
