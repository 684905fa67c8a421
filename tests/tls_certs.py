"""Certificates for the TLS tests, made with the ``openssl`` command (Debian's package):
a test authority, a router certificate for its IP address, client certificates."""
import subprocess


def _openssl(*args: str, cwd) -> None:
    proc = subprocess.run(["openssl", *args], cwd=cwd, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, f"openssl {' '.join(args)}: {proc.stderr.strip()}"


def make_certificates(folder, router_ip: str, clients: list[str]) -> dict[str, dict[str, str]]:
    """A test authority, the router's certificate for ``router_ip`` and a client certificate
    per host: {name: {ZENOH_TLS_*: path}}."""
    folder.mkdir()
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    _openssl("req", "-x509", *ec, "-keyout", "ca.key", "-out", "ca.pem", "-days", "1",
             "-subj", "/CN=flatnav test authority", cwd=folder)
    out = {}
    for name, san, usage in [("router", f"IP:{router_ip}", "serverAuth"),
                             *((c, f"DNS:{c}.flatnav.test", "clientAuth") for c in clients)]:
        (folder / f"{name}.ext").write_text(
            f"subjectAltName={san}\nbasicConstraints=CA:FALSE\n"
            f"keyUsage=digitalSignature\nextendedKeyUsage={usage}\n")
        _openssl("req", *ec, "-keyout", f"{name}.key", "-out", f"{name}.csr",
                 "-subj", f"/CN={name}", cwd=folder)
        _openssl("x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca.key",
                 "-CAcreateserial", "-days", "1", "-extfile", f"{name}.ext",
                 "-out", f"{name}.pem", cwd=folder)
        out[name] = {"ZENOH_TLS_ROOT_CA": str(folder / "ca.pem"),
                     "ZENOH_TLS_CERT": str(folder / f"{name}.pem"),
                     "ZENOH_TLS_KEY": str(folder / f"{name}.key")}
    return out
