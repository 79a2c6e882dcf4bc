#!/usr/bin/env python3
"""Checks a cosim MCAP log with third-party tools: the `mcap` package from PyPI reads it, and
the `jsonschema` package validates every message against the JSON Schema stored in the log for
its channel (and, with --foxglove-npm, the viz messages against the official Foxglove schemas).

usage: check_mcap.py LOG EXPECT.json [--foxglove-npm DIR]

EXPECT.json:
  {"channels": {"/dem/kinematics": {"schema": "cosim.ParticleKinematics", "count": 20}, ...},
   "metadata": {"mode": "thread", ...},           # entries that must be in the "cosim" record
   "attachments": ["scene.toml"],
   "probe": {"topic": "/dem/kinematics", "index": 0,        # a message to decode field by field
             "f64": {"positions_m": [..first values..]}, "u32": {"ids": [..]}}}

Prints one line per check and "N passed, M failed"; exits 1 on any failure, 2 on a missing tool.
Used by tests/tests/mcap_pypi_reader.rs and tests/tests/mcap_foxglove_schemas.rs.
"""

import base64
import json
import os
import shutil
import struct
import subprocess
import sys

HINT = "install with: python3 -m pip install -r tests/python/requirements.txt"

try:
    from mcap.reader import make_reader
except ImportError:
    print(f"MISSING the PyPI package 'mcap'; {HINT}")
    sys.exit(2)
try:
    import jsonschema
except ImportError:
    print(f"MISSING the PyPI package 'jsonschema'; {HINT}")
    sys.exit(2)

passed = 0
failed = 0


def check(ok, what):
    global passed, failed
    if ok:
        passed += 1
        print(f"ok   {what}")
    else:
        failed += 1
        print(f"FAIL {what}")


def validator(schema):
    cls = jsonschema.validators.validator_for(schema, default=jsonschema.Draft7Validator)
    cls.check_schema(schema)
    return cls(schema)


def official_foxglove_schemas(npm_dir):
    """The official Foxglove JSON schemas from the npm package @foxglove/schemas."""
    module = os.path.join(npm_dir, "node_modules", "@foxglove", "schemas", "jsonschema.js")
    if shutil.which("node") is None:
        print("MISSING node (Node.js); install it (Debian: apt-get install nodejs)")
        sys.exit(2)
    if not os.path.exists(module):
        print(f"MISSING {module}; install with: npm ci --prefix tests/foxglove")
        sys.exit(2)
    script = (
        "const s = require(process.argv[1]);"
        "const out = {};"
        "for (const k of Object.keys(s)) out['foxglove.' + k] = s[k];"
        "process.stdout.write(JSON.stringify(out));"
    )
    res = subprocess.run(["node", "-e", script, module], capture_output=True, text=True, check=True)
    return json.loads(res.stdout)


def le_array(text, fmt):
    raw = base64.b64decode(text, validate=True)
    size = struct.calcsize("<" + fmt)
    assert len(raw) % size == 0, f"{len(raw)} bytes is not a whole number of {fmt}"
    return list(struct.unpack("<%d%s" % (len(raw) // size, fmt), raw))


def main():
    args = sys.argv[1:]
    npm_dir = None
    if "--foxglove-npm" in args:
        i = args.index("--foxglove-npm")
        npm_dir = args[i + 1]
        del args[i : i + 2]
    if len(args) != 2:
        print(__doc__)
        sys.exit(2)
    log_path, expect_path = args
    with open(expect_path) as f:
        expect = json.load(f)
    official = official_foxglove_schemas(npm_dir) if npm_dir else {}

    counts = {}
    schemas = {}
    validators = {}
    official_validated = {}
    probe = expect.get("probe")
    probe_seen = 0
    bad_messages = []
    with open(log_path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        header = reader.get_header()
        check(header.profile == "cosim", f"header profile is 'cosim' (got {header.profile!r})")
        summary = reader.get_summary()
        check(summary is not None, "the log has a summary section")
        for schema, channel, message in reader.iter_messages():
            topic = channel.topic
            counts[topic] = counts.get(topic, 0) + 1
            if topic not in schemas:
                schemas[topic] = (schema.name, schema.encoding, channel.message_encoding)
                validators[topic] = validator(json.loads(schema.data))
            doc = json.loads(message.data)
            errors = list(validators[topic].iter_errors(doc))
            if errors:
                bad_messages.append(f"{topic} #{counts[topic] - 1}: {errors[0].message}")
            if schema.name in official:
                errs = list(validator(official[schema.name]).iter_errors(doc))
                if errs:
                    path = "/".join(str(p) for p in errs[0].absolute_path)
                    bad_messages.append(f"{topic} vs official {schema.name} at {path}: {errs[0].message}")
                if schema.name not in official_validated:
                    # The validator must bite: the same message without a required field fails.
                    required = official[schema.name].get("required", [])
                    broken = {k: v for k, v in doc.items() if k != required[0]} if required else None
                    check(broken is not None and not validator(official[schema.name]).is_valid(broken),
                          f"official {schema.name} refuses the message without '{required[0] if required else '?'}'")
                official_validated[schema.name] = official_validated.get(schema.name, 0) + 1
            if probe and topic == probe["topic"]:
                if probe_seen == probe["index"]:
                    for field, want in probe.get("f64", {}).items():
                        got = le_array(doc[field], "d")[: len(want)]
                        check(got == want, f"probe {topic}.{field} decodes to the values written")
                    for field, want in probe.get("u32", {}).items():
                        got = le_array(doc[field], "I")[: len(want)]
                        check(got == want, f"probe {topic}.{field} decodes to the values written")
                probe_seen += 1

        want_channels = expect["channels"]
        check(sorted(counts) == sorted(want_channels),
              f"topics {sorted(counts)} == expected {sorted(want_channels)}")
        for topic, want in want_channels.items():
            got = counts.get(topic, 0)
            check(got == want["count"], f"{topic}: {got} messages (expected {want['count']})")
            if topic in schemas:
                name, enc, menc = schemas[topic]
                check(name == want["schema"], f"{topic}: schema name {name!r}")
                check(enc == "jsonschema", f"{topic}: schema encoding {enc!r} is jsonschema")
                check(menc == "json", f"{topic}: message encoding {menc!r} is json")
        if summary is not None and "chunk_compression" in expect:
            kinds = sorted({c.compression for c in summary.chunk_indexes})
            check(kinds == [expect["chunk_compression"]],
                  f"chunks compressed with {kinds} (expected [{expect['chunk_compression']!r}])")
        if summary is not None and summary.statistics is not None:
            by_id = {c.id: c.topic for c in summary.channels.values()}
            stat_counts = {by_id[k]: v for k, v in summary.statistics.channel_message_counts.items()}
            check(stat_counts == counts, "summary statistics count the same messages as the scan")
        check(not bad_messages, "every message validates against its channel's schema"
              + ("" if not bad_messages else ": " + "; ".join(bad_messages[:5])))
        if probe:
            check(probe_seen > probe["index"], f"probe message {probe['topic']} #{probe['index']} found")
        if npm_dir:
            for name in expect.get("official", []):
                check(official_validated.get(name, 0) > 0,
                      f"{official_validated.get(name, 0)} messages validated against official {name}")

        meta = {}
        for m in reader.iter_metadata():
            if m.name == "cosim":
                meta.update(m.metadata)
        for k, v in expect.get("metadata", {}).items():
            check(meta.get(k) == v, f"metadata {k} = {meta.get(k)!r} (expected {v!r})")
        names = [a.name for a in reader.iter_attachments()]
        for a in expect.get("attachments", []):
            check(a in names, f"attachment {a} present (found {names})")

    print(f"{passed} passed, {failed} failed")
    sys.exit(0 if failed == 0 else 1)


if __name__ == "__main__":
    main()
