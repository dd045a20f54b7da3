// JSON pointers (RFC 6901) into the scenario: the form's fields name what they edit by one
// (data-path), and so do the validator's messages.

const unescapeToken = (t) => t.replace(/~1/g, '/').replace(/~0/g, '~');
export function getPtr(obj, ptr) {
  return ptr.split('/').slice(1).map(unescapeToken).reduce((o, k) => (o == null ? undefined : o[k]), obj);
}
export function setPtr(obj, ptr, value) {
  const keys = ptr.split('/').slice(1).map(unescapeToken);
  let o = obj;
  for (const k of keys.slice(0, -1)) o = o[k];
  o[keys[keys.length - 1]] = value;
}
