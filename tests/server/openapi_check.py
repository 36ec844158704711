#!/usr/bin/env python3
"""Checks recorded server answers against OpenAPI documents (the server tests call it).

  openapi_check.py --spec FILE[=PREFIX] [--spec ...] RECORDS.ndjson

Each line of RECORDS is one answer the tests received:
  {"method": "GET", "path": "/api/v1/tags?x=1", "status": 200, "content_type": "application/json", "body": "..."}
or one WebSocket message checked against a named schema of a spec:
  {"schema": "LiveMessage", "spec_prefix": "", "body": "..."}
PREFIX is the path the document's paths hang under ("/v2" for the omlox hub API). Exits 0 when every
answer matches: a documented path and method, a documented status (or "default"), a documented
content type, and a JSON body valid against its schema. Integers must be JSON integers (5000, not
5000.0), "uuid" and "date-time" formats are checked (RFC 3339 with Z). Paths outside /api/, /v2,
/ws/, /healthz and /metrics are the web page's static files and are not checked. Exits 1 listing what failed,
77 when jsonschema is not installed (Debian: python3-jsonschema).
"""
import json
import re
import sys
import warnings

try:
    import jsonschema
    from jsonschema import validators
except ImportError:
    print("openapi_check: python3-jsonschema is not installed", file=sys.stderr)
    sys.exit(77)

warnings.filterwarnings("ignore", category=DeprecationWarning)

UUID = re.compile(r"^[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}$")
RFC3339_Z = re.compile(r"^\d{4}-\d{2}-\d{2}T\d{2}:\d{2}:\d{2}(\.\d+)?Z$")


def convert_nullable(node):
    """OpenAPI 3.0 `nullable: true` -> JSON Schema's null type (3.1 documents pass unchanged)."""
    if isinstance(node, list):
        return [convert_nullable(x) for x in node]
    if not isinstance(node, dict):
        return node
    out = {k: convert_nullable(v) for k, v in node.items()}
    if out.pop("nullable", False):
        if "type" in out and isinstance(out["type"], str):
            out["type"] = [out["type"], "null"]
            if "enum" in out:
                out["enum"] = list(out["enum"]) + [None]
        else:
            out = {"anyOf": [out, {"type": "null"}]}
    return out


def patch_omlox_defects(doc):
    """The three known defects of the omlox OpenAPI file (OMLOX.md, introduction)."""
    schemas = doc.get("components", {}).get("schemas", {})
    if "WebsocketError" in schemas:
        schemas["WebsocketError"]["properties"]["code"] = {"type": "integer", "minimum": 10000, "maximum": 10007}
    if "WebsocketMessage" in schemas:
        schemas["WebsocketMessage"]["properties"]["payload"]["items"] = {}
    for name in ("WebsocketMessage", "WebsocketSubscriptionResponse", "WebsocketSubscriptionRequest"):
        topic = schemas.get(name, {}).get("properties", {}).get("topic")
        if topic and "enum" in topic:
            topic["enum"] = list(topic["enum"]) + [t + ":geojson" for t in ("location_updates", "fence_events")]


def make_validator_class():
    def is_integer(_checker, instance):
        return isinstance(instance, int) and not isinstance(instance, bool)

    base = validators.Draft7Validator
    checker = base.TYPE_CHECKER.redefine("integer", is_integer)
    return validators.extend(base, type_checker=checker)


FORMATS = jsonschema.FormatChecker(formats=())


@FORMATS.checks("uuid")
def _is_uuid(value):
    return not isinstance(value, str) or bool(UUID.match(value))


@FORMATS.checks("date-time")
def _is_date_time(value):
    return not isinstance(value, str) or bool(RFC3339_Z.match(value))


class Spec:
    def __init__(self, path, prefix):
        with open(path) as f:
            self.doc = convert_nullable(json.load(f))
        self.prefix = prefix.rstrip("/")
        patch_omlox_defects(self.doc)
        self.cls = make_validator_class()
        self.resolver = jsonschema.RefResolver.from_schema(self.doc)
        self.routes = []
        for template, item in self.doc.get("paths", {}).items():
            pattern = "^" + re.sub(r"\\\{[^}]+\\\}", "[^/]+", re.escape(self.prefix + template)) + "$"
            literal = template.count("{")
            self.routes.append((literal, re.compile(pattern), template, item))
        self.routes.sort(key=lambda r: r[0])  # literal paths before templated ones

    def validate(self, schema, value):
        v = self.cls(schema, resolver=self.resolver, format_checker=FORMATS)
        errors = sorted(v.iter_errors(value), key=lambda e: list(e.path))
        return ["%s: %s" % ("/".join(str(p) for p in e.path) or "(root)", e.message) for e in errors[:5]]

    def deref(self, node):
        """A response or parameter object given as {"$ref": "#/components/..."}."""
        while isinstance(node, dict) and "$ref" in node:
            target = self.doc
            for part in node["$ref"].lstrip("#/").split("/"):
                target = target[part]
            node = target
        return node

    def error_schema(self):
        if "Error" in self.doc.get("components", {}).get("schemas", {}):
            return {"$ref": "#/components/schemas/Error"}
        return None

    def route(self, path):
        for _literal, pattern, template, item in self.routes:
            if pattern.match(path):
                return template, item
        return None, None


def check_answer(specs, rec):
    method = rec["method"].lower()
    path = rec["path"].split("?", 1)[0]
    status = rec["status"]
    where = "%s %s -> %d" % (rec["method"], rec["path"], status)
    if not (path.startswith(("/api/", "/v2/", "/ws/")) or path in ("/v2", "/healthz", "/metrics")):
        return []  # the web page's static files: not API
    spec = max((s for s in specs if path.startswith(s.prefix + "/") or path == s.prefix),
               key=lambda s: len(s.prefix), default=None)
    if spec is None:
        return ["%s: no document covers this path" % where]
    template, item = spec.route(path)
    if item is None:
        # A refused request to a path nobody serves (404, or 401 before routing): an Error.
        if status >= 400 and spec.error_schema() is not None and rec.get("body"):
            try:
                value = json.loads(rec["body"])
            except ValueError:
                return ["%s: error body is not JSON: %.200s" % (where, rec["body"])]
            return ["%s: %s" % (where, m) for m in spec.validate(spec.error_schema(), value)]
        return ["%s: path not in the document" % where]
    operation = item.get(method if method != "head" else "get")
    if operation is None:
        return ["%s: method not documented for %s" % (where, template)]
    responses = operation.get("responses", {})
    response = spec.deref(responses.get(str(status)) or responses.get("%dXX" % (status // 100))
                          or responses.get("default"))
    if response is None:
        return ["%s: status not documented for %s" % (where, template)]
    body = rec.get("body", "")
    if method == "head" or status in (204, 304) or body == "":
        return []
    content = response.get("content", {})
    ctype = rec.get("content_type", "").split(";", 1)[0].strip()
    media = content.get(ctype)
    if media is None:
        return ["%s: content type %r not documented (%s)" % (where, ctype, ", ".join(content) or "none")]
    schema = media.get("schema")
    if schema is None or not (ctype.endswith("json") and not ctype.endswith("ndjson")):
        return []
    try:
        value = json.loads(body)
    except ValueError as e:
        return ["%s: body is not JSON (%s): %.200s" % (where, e, body)]
    return ["%s: %s" % (where, m) for m in spec.validate(schema, value)]


def check_message(specs, rec):
    prefix = rec.get("spec_prefix", "")
    spec = next((s for s in specs if s.prefix == prefix.rstrip("/")), None)
    name = rec["schema"]
    where = "message %s (%.120s)" % (name, rec.get("body", ""))
    if spec is None or name not in spec.doc.get("components", {}).get("schemas", {}):
        return ["%s: no schema %s" % (where, name)]
    try:
        value = json.loads(rec["body"])
    except ValueError as e:
        return ["%s: not JSON (%s)" % (where, e)]
    return ["%s: %s" % (where, m) for m in spec.validate({"$ref": "#/components/schemas/" + name}, value)]


def main(argv):
    specs = []
    records = None
    i = 1
    while i < len(argv):
        if argv[i] == "--spec":
            path, _, prefix = argv[i + 1].partition("=")
            specs.append(Spec(path, prefix))
            i += 2
        else:
            records = argv[i]
            i += 1
    if not specs or records is None:
        print(__doc__, file=sys.stderr)
        return 2
    failures = []
    n = 0
    with open(records) as f:
        for line in f:
            if not line.strip():
                continue
            rec = json.loads(line)
            n += 1
            failures += check_message(specs, rec) if "schema" in rec else check_answer(specs, rec)
    for failure in failures:
        print("openapi_check: " + failure)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
