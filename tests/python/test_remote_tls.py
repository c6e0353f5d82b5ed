"""RemoteVectorEnv over TLS with client certificates: a CA, a server certificate (IP SAN
127.0.0.1) and client certificates made here with the ``openssl`` CLI (skipped without it);
the server listens on ``tls/127.0.0.1:PORT`` and requires client auth. A client with a
certificate of the CA steps bit-identically to the in-process env; one without a
certificate, or with one of another CA, raises ServerError within its timeout."""

from __future__ import annotations

import shutil
import subprocess
import time

import numpy as np
import pytest
from server_util import CHEAP, Server

import vortex_gym
from vortex_gym.remote import RemoteVectorEnv

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl CLI")


def openssl(*args, cwd):
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True, timeout=60)


def make_ca(d, name):
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    openssl("req", "-x509", *ec, "-keyout", f"{name}-ca.key", "-out", f"{name}-ca.pem", "-days", "2",
            "-subj", f"/CN={name} test CA", cwd=d)  # fmt: skip
    return d / f"{name}-ca.pem"


def make_leaf(d, ca, name, san):
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    openssl("req", *ec, "-keyout", f"{name}.key", "-out", f"{name}.csr", "-subj", f"/CN={name}", cwd=d)
    (d / f"{name}.ext").write_text(f"subjectAltName={san}\n")
    openssl("x509", "-req", "-in", f"{name}.csr", "-CA", f"{ca}-ca.pem", "-CAkey", f"{ca}-ca.key",
            "-CAcreateserial", "-out", f"{name}.pem", "-days", "2", "-extfile", f"{name}.ext", cwd=d)  # fmt: skip
    return d / f"{name}.pem", d / f"{name}.key"


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    d = tmp_path_factory.mktemp("pki")
    ca = make_ca(d, "good")
    make_ca(d, "rogue")
    server = make_leaf(d, "good", "server", "IP:127.0.0.1")
    client = make_leaf(d, "good", "client", "DNS:trainer")
    rogue = make_leaf(d, "rogue", "rogue-client", "DNS:trainer")
    return {"ca": ca, "server": server, "client": client, "rogue": rogue}


def test_a_client_with_a_certificate_steps_and_others_are_refused(pki):
    cert, key = pki["server"]
    s = Server("--tls-root-ca", str(pki["ca"]), "--tls-cert", str(cert), "--tls-key", str(key),
               "--tls-client-auth", scheme="tls")  # fmt: skip
    try:
        assert s.endpoint.startswith("tls/")
        good = {"root_ca": pki["ca"], "cert": pki["client"][0], "key": pki["client"][1]}
        env = RemoteVectorEnv(2, connect=s.endpoint, namespace=s.namespace, timeout=5.0, tls=good, **CHEAP)
        local = vortex_gym.VortexVectorEnv(2, **CHEAP)
        try:
            np.testing.assert_array_equal(env.reset(seed=3)[0], local.reset(seed=3)[0])
            a = np.array([[0.1, -0.2], [0.3, 0.4]])
            for x, y in zip(env.step(a)[:4], local.step(a)[:4]):
                np.testing.assert_array_equal(x, y)
        finally:
            local.close()
        refused = {
            "no certificate": {"root_ca": pki["ca"]},
            "another CA's certificate": {"root_ca": pki["ca"], "cert": pki["rogue"][0], "key": pki["rogue"][1]},
        }
        for what, tls in refused.items():
            t0 = time.monotonic()
            with pytest.raises(vortex_gym.ServerError, match="cannot connect"):
                RemoteVectorEnv(1, connect=s.endpoint, namespace=s.namespace, timeout=5.0, tls=tls, **CHEAP)
            assert time.monotonic() - t0 < 6.0, what
        # The server kept serving the good client.
        assert np.isfinite(env.step(a)[1]).all()
        env.close()
    finally:
        s.stop()


def test_tls_argument_is_checked(pki, tmp_path):
    with pytest.raises(vortex_gym.ConfigError, match="allowed a dict"):
        RemoteVectorEnv(1, connect="tls/127.0.0.1:1", tls={"ca": "x"})
    with pytest.raises(vortex_gym.ConfigError, match="go together"):
        RemoteVectorEnv(1, connect="tls/127.0.0.1:1", tls={"root_ca": pki["ca"], "cert": pki["client"][0]})
    with pytest.raises(vortex_gym.ConfigError, match="no such file"):
        RemoteVectorEnv(1, connect="tls/127.0.0.1:1", tls={"root_ca": tmp_path / "nope.pem"})


def test_tls_applies_to_every_endpoint(pki):
    """Envs over two TLS servers (client auth required by both): the `tls` files go to the
    session of each endpoint; the rollout equals the in-process one."""
    cert, key = pki["server"]
    opts = ("--tls-root-ca", str(pki["ca"]), "--tls-cert", str(cert), "--tls-key", str(key), "--tls-client-auth")
    a = Server(*opts, id="tls-a", scheme="tls")
    try:
        b = Server(*opts, namespace=a.namespace, id="tls-b", scheme="tls")
    except BaseException:
        a.stop()
        raise
    try:
        good = {"root_ca": pki["ca"], "cert": pki["client"][0], "key": pki["client"][1]}
        env = RemoteVectorEnv(3, endpoints=[a.endpoint, b.endpoint], namespace=a.namespace, timeout=5.0, tls=good, **CHEAP)
        local = vortex_gym.VortexVectorEnv(3, **CHEAP)
        try:
            assert env.server_ids == ["tls-a", "tls-b"]
            np.testing.assert_array_equal(env.reset(seed=5)[0], local.reset(seed=5)[0])
            a_ = np.array([[0.1, -0.2], [0.3, 0.4], [-0.6, 0.0]])
            for x, y in zip(env.step(a_)[:4], local.step(a_)[:4]):
                np.testing.assert_array_equal(x, y)
        finally:
            env.close()
            local.close()
        # Without a client certificate the second endpoint refuses as well.
        with pytest.raises(vortex_gym.ServerError, match="cannot connect"):
            RemoteVectorEnv(1, endpoints=[b.endpoint], namespace=a.namespace, timeout=5.0, tls={"root_ca": pki["ca"]}, **CHEAP)
    finally:
        a.stop()
        b.stop()
