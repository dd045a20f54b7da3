// What the page says: the status line, the progress bar, and messages next to the fields
// they are about (aria-invalid, aria-describedby).
import { $ } from './dom.js';

// The form's messages (not the sweep panel's: it has its own, see sweepGrid).
export function clearErrors() {
  document.querySelectorAll('.field-error').forEach((e) => { if (!e.closest('#sweep-panel')) e.remove(); });
  document.querySelectorAll('.invalid, [aria-invalid]').forEach((e) => { if (!e.closest('#sweep-panel')) unmarkInvalid(e); });
  $('errors').textContent = '';
}

export function unmarkInvalid(el) {
  el.classList.remove('invalid');
  el.removeAttribute('aria-invalid');
  el.removeAttribute('aria-describedby');
}

// A message next to a field: the field is marked invalid, and the message is its
// description for assistive technology (aria-invalid, aria-describedby).
const fieldErrors = { count: 0 }; // for the messages' ids
export function showFieldError(el, message) {
  el.classList.add('invalid');
  const p = document.createElement('p');
  p.className = 'field-error';
  p.textContent = message;
  fieldErrors.count += 1;
  p.id = `field-error-${fieldErrors.count}`;
  el.setAttribute('aria-invalid', 'true');
  el.setAttribute('aria-describedby', [el.getAttribute('aria-describedby'), p.id].filter(Boolean).join(' '));
  // Errors about the object's pose belong to the whole set-up section.
  const anchor = el.id === 'pose0-pos' && message.includes('object.pose0') ? $('pose0-fields')
    : el.closest('.sigma') || el.closest('.modes') || el.closest('label') || el;
  if (anchor.id === 'pose0-fields') anchor.append(p); else anchor.after(p);
  // A message inside a closed "poses" box opens it.
  const box = anchor.closest('details');
  if (box) box.open = true;
}

export function setStatus(text) { $('status').textContent = text; }
export function setProgress(f) { $('progress').value = Math.max(0, Math.min(1, f)); }

export function clearFieldError(el) {
  for (const id of (el.getAttribute('aria-describedby') || '').split(' ')) if (id.startsWith('field-error-')) $(id)?.remove();
  unmarkInvalid(el);
}
