"""Secured deployment: certificates (pki), the access-control list (acl), the team directory (layout), commands.

`mrta secure init DIR --scenario S` makes a CA and one mutual-TLS identity per
process; `mrta launch S --secure DIR` and `mrta <node> --secure DIR --name NAME`
use them (mrta.wire.session reads DIR/<name>.json5). docs/deploy.md is the guide.
"""
