"""The certificates of a secured team (the `cryptography` package; no shell-outs).

One root CA signs, for every identity, an *issuer* CA that signs exactly that
identity's certificate (its private key is thrown away after that one
signature, so no other certificate can ever chain to it):

    mrta-ca (root; DIR/ca.key, keep it offline)
      +- mrta-issuer-<name> (key discarded)
           +- <name> (CN = name: the subject of the router's access control)

Processes check the router against the root. The router checks a client
against a *trust bundle* of the issuers of the identities not revoked, not the
root: zenoh's TLS has no CRL, so revoking an identity removes its issuer from
the bundle and the TLS handshake itself fails (mrta/secure/layout.py).
Keys are ECDSA P-256; certificates last `VALID_DAYS`.
"""

from __future__ import annotations

import datetime
import ipaddress
from dataclasses import dataclass

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

VALID_DAYS = 825  # the longest TLS leaf lifetime clients commonly accept
ROOT_CN = "mrta-ca"


@dataclass(frozen=True)
class Issued:
    """One identity's certificate chain (leaf, then its issuer) and private key, PEM-encoded."""

    name: str
    chain_pem: bytes
    issuer_pem: bytes
    key_pem: bytes


def new_key() -> ec.EllipticCurvePrivateKey:
    return ec.generate_private_key(ec.SECP256R1())


def key_pem(key) -> bytes:
    return key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )


def cert_pem(cert: x509.Certificate) -> bytes:
    return cert.public_bytes(serialization.Encoding.PEM)


def _name(cn: str) -> x509.Name:
    return x509.Name(
        [x509.NameAttribute(NameOID.ORGANIZATION_NAME, "mrta"), x509.NameAttribute(NameOID.COMMON_NAME, cn)]
    )


def _usage(ca: bool) -> x509.KeyUsage:
    return x509.KeyUsage(
        digital_signature=True,
        content_commitment=False,
        key_encipherment=False,
        data_encipherment=False,
        key_agreement=False,
        key_cert_sign=ca,
        crl_sign=ca,
        encipher_only=False,
        decipher_only=False,
    )


def _builder(subject: str, public_key, issuer: x509.Name, days: int) -> x509.CertificateBuilder:
    now = datetime.datetime.now(datetime.timezone.utc)
    return (
        x509.CertificateBuilder()
        .subject_name(_name(subject))
        .issuer_name(issuer)
        .public_key(public_key)
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))  # clocks of other hosts a little behind
        .not_valid_after(now + datetime.timedelta(days=days))
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(public_key), critical=False)
    )


def new_root(days: int = VALID_DAYS + 365) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    """A self-signed root CA that may sign issuer CAs (path length 1)."""
    key = new_key()
    cert = (
        _builder(ROOT_CN, key.public_key(), _name(ROOT_CN), days)
        .add_extension(x509.BasicConstraints(ca=True, path_length=1), critical=True)
        .add_extension(_usage(ca=True), critical=True)
        .sign(key, hashes.SHA256())
    )
    return cert, key


def _san(hosts) -> x509.SubjectAlternativeName:
    names: list[x509.GeneralName] = []
    for h in hosts:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            names.append(x509.DNSName(h))
    return x509.SubjectAlternativeName(names)


def issue(name: str, root: x509.Certificate, root_key, hosts=(), days: int = VALID_DAYS) -> Issued:
    """An identity: its issuer CA signed by the root, and its certificate (CN = name) signed by that issuer.

    `hosts` (names or IP addresses) go into the certificate's subjectAltName: the router's
    certificate must name every host its clients dial (zenoh checks it, verify_name_on_connect).
    """
    issuer_key = new_key()
    issuer = (
        _builder(f"mrta-issuer-{name}", issuer_key.public_key(), root.subject, days)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(_usage(ca=True), critical=True)
        .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(root_key.public_key()), critical=False)
        .sign(root_key, hashes.SHA256())
    )
    key = new_key()
    leaf = (
        _builder(name, key.public_key(), issuer.subject, days)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(_usage(ca=False), critical=True)
        .add_extension(
            x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False
        )
        .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(issuer_key.public_key()), critical=False)
    )
    if hosts:
        leaf = leaf.add_extension(_san(hosts), critical=False)
    cert = leaf.sign(issuer_key, hashes.SHA256())
    return Issued(name, cert_pem(cert) + cert_pem(issuer), cert_pem(issuer), key_pem(key))


def common_name(chain_pem: bytes) -> str:
    """The CN of the first certificate of a PEM chain."""
    cert = x509.load_pem_x509_certificates(chain_pem)[0]
    value = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value
    return value if isinstance(value, str) else value.decode()
