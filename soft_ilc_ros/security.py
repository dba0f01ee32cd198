# Copyright 2026 soft_ilc_ros maintainers
#
# Redistribution and use in source and binary forms, with or without
# modification, are permitted provided that the following conditions are met:
#
#    * Redistributions of source code must retain the above copyright
#      notice, this list of conditions and the following disclaimer.
#
#    * Redistributions in binary form must reproduce the above copyright
#      notice, this list of conditions and the following disclaimer in the
#      documentation and/or other materials provided with the distribution.
#
#    * Neither the name of the copyright holder nor the names of its
#      contributors may be used to endorse or promote products derived from
#      this software without specific prior written permission.
#
# THIS SOFTWARE IS PROVIDED BY THE COPYRIGHT HOLDERS AND CONTRIBUTORS "AS IS"
# AND ANY EXPRESS OR IMPLIED WARRANTIES, INCLUDING, BUT NOT LIMITED TO, THE
# IMPLIED WARRANTIES OF MERCHANTABILITY AND FITNESS FOR A PARTICULAR PURPOSE
# ARE DISCLAIMED. IN NO EVENT SHALL THE COPYRIGHT HOLDER OR CONTRIBUTORS BE
# LIABLE FOR ANY DIRECT, INDIRECT, INCIDENTAL, SPECIAL, EXEMPLARY, OR
# CONSEQUENTIAL DAMAGES (INCLUDING, BUT NOT LIMITED TO, PROCUREMENT OF
# SUBSTITUTE GOODS OR SERVICES; LOSS OF USE, DATA, OR PROFITS; OR BUSINESS
# INTERRUPTION) HOWEVER CAUSED AND ON ANY THEORY OF LIABILITY, WHETHER IN
# CONTRACT, STRICT LIABILITY, OR TORT (INCLUDING NEGLIGENCE OR OTHERWISE)
# ARISING IN ANY WAY OUT OF THE USE OF THIS SOFTWARE, EVEN IF ADVISED OF THE
# POSSIBILITY OF SUCH DAMAGE.


"""
SROS2 keystore, enclaves and permissions without the ``ros2 security`` CLI (openssl only).

Builds the same layout as ``ros2 security create_keystore`` / ``create_enclave`` /
``create_permission`` (sros2, DDS-Security 1.1 "builtin" plugins)::

    KEYSTORE/public/ca.cert.pem            self-signed CA (EC prime256v1, SHA-256, CN=sros2CA)
    KEYSTORE/public/{identity,permissions}_ca.cert.pem -> ca.cert.pem
    KEYSTORE/private/ca.key.pem            (+ identity_ca / permissions_ca symlinks)
    KEYSTORE/enclaves/governance.xml|.p7s  domain rule: join access control, encrypted
    KEYSTORE/enclaves/<enclave>/           cert.pem, key.pem (CN=<enclave>), the CA symlinks,
                                           governance.p7s, permissions.xml|.p7s

``*.p7s`` files are S/MIME (PKCS#7, detached, text) signatures by the permissions CA, made
with ``openssl smime -sign -text`` exactly as sros2 does.  permissions.xml is translated from a
sros2 policy (``config/security/policy.xml``) the way sros2's ``permissions.xsl`` does:
topics become ``rt<fqn>``, a service server publishes ``rr<fqn>Reply`` and subscribes
``rq<fqn>Request`` (a client the reverse), ``~name`` expands to ``<ns>/<node>/name``, and every
grant allows ``ros_discovery_info`` and defaults to DENY.

Pure Python (no rclpy); needs the ``openssl`` executable.  Command line::

    python3 -m soft_ilc_ros.security create KEYSTORE [--policy POLICY] [--domain-id N]
    python3 -m soft_ilc_ros.security verify KEYSTORE
"""
from __future__ import annotations

import argparse
from datetime import datetime, timezone
import os
from pathlib import Path
import shutil
import subprocess
import sys
import tempfile
from typing import Iterable
import xml.etree.ElementTree as ET

__all__ = ['ENCLAVES', 'create_keystore', 'create_enclave', 'policy_enclaves',
           'permissions_from_policy', 'verify_signed', 'verify_keystore', 'default_policy',
           'SecurityError', 'main']

#: Enclave of each executable of this package (``--ros-args --enclave ENCLAVE``).
ENCLAVES = {
    'controller': '/soft_ilc_ros/controller',
    'sim_driver': '/soft_ilc_ros/sim_driver',
    'qbmove_driver': '/soft_ilc_ros/qbmove_driver',
    'soft-ilc': '/soft_ilc_ros/operator',
    'soft-ilc teach': '/soft_ilc_ros/teacher',
}
CA_COMMON_NAME = 'sros2CA'
VALIDITY_DAYS = 3650
_OMG_XSD = 'http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_{}.xsd'
_XSI = 'http://www.w3.org/2001/XMLSchema-instance'


class SecurityError(RuntimeError):
    """A keystore cannot be built or does not verify (the message says which file)."""


def default_policy() -> Path:
    """Return the policy shipped with the package (source tree or installed share dir)."""
    here = Path(__file__).resolve().parent
    candidates = [here.parent / 'config' / 'security' / 'policy.xml']
    candidates += [Path(p) / 'share' / 'soft_ilc_ros' / 'config' / 'security' / 'policy.xml'
                   for p in (sys.prefix, *os.environ.get('AMENT_PREFIX_PATH', '').split(':'))
                   if p]
    for path in candidates:
        if path.is_file():
            return path
    raise SecurityError('config/security/policy.xml not found (source tree or share dir)')


def _openssl(*args: str, stdin: bytes | None = None) -> bytes:
    exe = shutil.which('openssl')
    if exe is None:
        raise SecurityError('the openssl executable is not on PATH')
    proc = subprocess.run([exe, *args], input=stdin, capture_output=True)
    if proc.returncode != 0:
        raise SecurityError(f'openssl {args[0]} failed: {proc.stderr.decode().strip()}')
    return proc.stdout


def _symlink(target: str | Path, link: Path) -> None:
    if link.is_symlink() or link.exists():
        link.unlink()
    os.symlink(target, link)


def _ec_key(path: Path) -> None:
    pem = _openssl('genpkey', '-algorithm', 'EC', '-pkeyopt', 'ec_paramgen_curve:prime256v1')
    path.write_bytes(pem)
    path.chmod(0o600)


def _sign(ca_cert: Path, ca_key: Path, unsigned: Path, signed: Path) -> None:
    """S/MIME-sign ``unsigned`` (detached, text, SHA-256) into ``signed``."""
    _openssl('smime', '-sign', '-text', '-md', 'sha256', '-in', str(unsigned),
             '-out', str(signed), '-signer', str(ca_cert), '-inkey', str(ca_key))


def _cert_dates(cert: Path) -> tuple[str, str]:
    """Return (not_before, not_after) of a certificate as ISO 8601 UTC."""
    out = _openssl('x509', '-in', str(cert), '-noout', '-startdate', '-enddate').decode()
    dates = {}
    for line in out.splitlines():
        key, value = line.split('=', 1)
        stamp = datetime.strptime(' '.join(value.split()), '%b %d %H:%M:%S %Y GMT')
        dates[key] = stamp.replace(tzinfo=timezone.utc).isoformat()
    return dates['notBefore'], dates['notAfter']


def governance_xml(domain_id: int) -> str:
    """Return sros2's default governance document for one domain."""
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="{_XSI}" xsi:noNamespaceSchemaLocation="{_OMG_XSD.format('governance')}">
  <domain_access_rules>
    <domain_rule>
      <domains>
        <id>{int(domain_id)}</id>
      </domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
      <rtps_protection_kind>SIGN</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>*</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
          <data_protection_kind>ENCRYPT</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
"""


def create_keystore(keystore: Path, domain_id: int = 0) -> Path:
    """
    Create the CA and the signed governance of a keystore (``ros2 security create_keystore``).

    An existing CA is kept; the governance is written and signed only when missing.
    """
    keystore = Path(keystore)
    for sub in ('public', 'private', 'enclaves'):
        (keystore / sub).mkdir(parents=True, exist_ok=True)
    ca_key = keystore / 'private' / 'ca.key.pem'
    ca_cert = keystore / 'public' / 'ca.cert.pem'
    if not (ca_key.is_file() and ca_cert.is_file()):
        _ec_key(ca_key)
        _openssl('req', '-new', '-x509', '-key', str(ca_key), '-out', str(ca_cert),
                 '-subj', f'/CN={CA_COMMON_NAME}', '-days', str(VALIDITY_DAYS), '-sha256',
                 '-addext', 'basicConstraints=critical,CA:TRUE,pathlen:1')
        for kind in ('identity_ca', 'permissions_ca'):
            _symlink('ca.cert.pem', keystore / 'public' / f'{kind}.cert.pem')
            _symlink('ca.key.pem', keystore / 'private' / f'{kind}.key.pem')
    gov = keystore / 'enclaves' / 'governance.xml'
    if not gov.is_file():
        gov.write_text(governance_xml(domain_id))
    signed = keystore / 'enclaves' / 'governance.p7s'
    if not signed.is_file():
        _sign(ca_cert, ca_key, gov, signed)
    return keystore


def _fqn(name: str, ns: str, node: str) -> str:
    """Resolve a policy name like sros2's permissions.xsl (``/abs``, ``~private``, relative)."""
    ns = ns if ns.endswith('/') else ns + '/'
    if name.startswith('/'):
        return name
    if name.startswith('~'):
        return ns + node + name[1:]
    return ns + name


def _find_enclave(policy: ET.Element, enclave: str) -> ET.Element:
    for element in policy.iter('enclave'):
        if element.get('path') == enclave:
            return element
    raise SecurityError(f'the policy has no <enclave path="{enclave}">')


def policy_enclaves(policy_file: Path) -> list[str]:
    """Return the enclave paths a sros2 policy file defines."""
    root = ET.parse(policy_file).getroot()
    return [e.get('path') for e in root.iter('enclave')]


def _rules(profiles: Iterable[ET.Element], qualifier: str) -> tuple[list[str], list[str]]:
    """Return (publish, subscribe) DDS topic names granted ``qualifier`` by the profiles."""
    pub, sub = set(), set()
    for profile in profiles:
        ns, node = profile.get('ns', '/'), profile.get('node', '')
        for group in profile:
            names = [_fqn((child.text or '').strip(), ns, node) for child in group]
            if group.tag == 'topics':
                if group.get('publish') == qualifier:
                    pub.update('rt' + n for n in names)
                if group.get('subscribe') == qualifier:
                    sub.update('rt' + n for n in names)
            elif group.tag == 'services':
                if group.get('reply') == qualifier:
                    pub.update(f'rr{n}Reply' for n in names)
                    sub.update(f'rq{n}Request' for n in names)
                if group.get('request') == qualifier:
                    pub.update(f'rq{n}Request' for n in names)
                    sub.update(f'rr{n}Reply' for n in names)
            elif group.tag == 'actions' and group.get(qualifier.lower()):
                raise SecurityError('actions are not used by soft_ilc_ros policies')
    return sorted(pub), sorted(sub)


def _rule(tag: str, domain_id: int, pub: list[str], sub: list[str]) -> ET.Element:
    rule = ET.Element(tag)
    ET.SubElement(ET.SubElement(rule, 'domains'), 'id').text = str(int(domain_id))
    for kind, names in (('publish', pub), ('subscribe', sub)):
        if names:
            topics = ET.SubElement(ET.SubElement(rule, kind), 'topics')
            for name in names:
                ET.SubElement(topics, 'topic').text = name
    return rule


def permissions_from_policy(policy_file: Path, enclave: str, domain_id: int,
                            not_before: str, not_after: str) -> str:
    """Return the DDS permissions document of one enclave of a sros2 policy file."""
    policy = ET.parse(policy_file).getroot()
    profiles = list(_find_enclave(policy, enclave).iter('profile'))
    dds = ET.Element('dds', {'xmlns:xsi': _XSI,
                             'xsi:noNamespaceSchemaLocation': _OMG_XSD.format('permissions')})
    grant = ET.SubElement(ET.SubElement(dds, 'permissions'), 'grant', {'name': enclave})
    ET.SubElement(grant, 'subject_name').text = f'CN={enclave}'
    validity = ET.SubElement(grant, 'validity')
    ET.SubElement(validity, 'not_before').text = not_before
    ET.SubElement(validity, 'not_after').text = not_after
    deny = _rules(profiles, 'DENY')
    if deny[0] or deny[1]:
        grant.append(_rule('deny_rule', domain_id, *deny))
    allow = _rules(profiles, 'ALLOW')
    if allow[0] or allow[1]:
        grant.append(_rule('allow_rule', domain_id, *allow))
    grant.append(_rule('allow_rule', domain_id, ['ros_discovery_info'], ['ros_discovery_info']))
    ET.SubElement(grant, 'default').text = 'DENY'
    ET.indent(dds)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(dds, 'unicode') + '\n'


def create_enclave(keystore: Path, enclave: str, policy_file: Path | None = None,
                   domain_id: int = 0) -> Path:
    """
    Create one enclave (``ros2 security create_enclave`` + ``create_permission``).

    The identity certificate (CN = the enclave path) is signed by the keystore's identity CA;
    permissions.xml comes from ``policy_file`` (default: the package policy) and is signed by
    the permissions CA.  Returns the enclave directory.
    """
    keystore = Path(keystore)
    if not enclave.startswith('/') or '..' in enclave.split('/'):
        raise SecurityError(f'enclave {enclave!r}: must be an absolute ROS namespace')
    if not (keystore / 'enclaves' / 'governance.p7s').is_file():
        raise SecurityError(f'{keystore} is not a keystore (create_keystore first)')
    key_dir = keystore / 'enclaves' / enclave.strip('/')
    key_dir.mkdir(parents=True, exist_ok=True)
    for cert in ('identity_ca.cert.pem', 'permissions_ca.cert.pem'):
        _symlink(os.path.relpath(keystore / 'public' / cert, key_dir), key_dir / cert)
    _symlink(os.path.relpath(keystore / 'enclaves' / 'governance.p7s', key_dir),
             key_dir / 'governance.p7s')
    key, cert = key_dir / 'key.pem', key_dir / 'cert.pem'
    if not (key.is_file() and cert.is_file()):
        _ec_key(key)
        with tempfile.TemporaryDirectory() as tmp:
            csr, ext = Path(tmp) / 'req.csr', Path(tmp) / 'ext.cnf'
            ext.write_text('basicConstraints=CA:FALSE\n')
            subject = '/CN=' + enclave.replace('/', '\\/')     # '/' separates RDNs
            _openssl('req', '-new', '-key', str(key), '-subj', subject, '-out', str(csr))
            _openssl('x509', '-req', '-in', str(csr), '-CA',
                     str(keystore / 'public' / 'identity_ca.cert.pem'),
                     '-CAkey', str(keystore / 'private' / 'identity_ca.key.pem'),
                     '-CAcreateserial', '-CAserial', str(Path(tmp) / 'ca.srl'),
                     '-days', str(VALIDITY_DAYS), '-sha256', '-extfile', str(ext),
                     '-out', str(cert))
    not_before, not_after = _cert_dates(cert)
    permissions = key_dir / 'permissions.xml'
    permissions.write_text(permissions_from_policy(policy_file or default_policy(), enclave,
                                                   domain_id, not_before, not_after))
    _sign(keystore / 'public' / 'permissions_ca.cert.pem',
          keystore / 'private' / 'permissions_ca.key.pem', permissions,
          key_dir / 'permissions.p7s')
    return key_dir


def verify_signed(signed: Path, ca_cert: Path) -> bytes:
    """
    Verify an S/MIME file against the CA (``openssl smime -verify``); return its content.

    The content is returned with the canonical CRLF line ends of S/MIME turned back into LF.
    """
    out = _openssl('smime', '-verify', '-text', '-in', str(signed), '-CAfile', str(ca_cert))
    return out.replace(b'\r\n', b'\n')


def verify_keystore(keystore: Path) -> list[str]:
    """
    Check every signature and identity certificate of a keystore against its CA.

    Returns the enclaves checked; raises :class:`SecurityError` naming the first bad file.
    """
    keystore = Path(keystore)
    ca = keystore / 'public' / 'permissions_ca.cert.pem'
    gov = keystore / 'enclaves' / 'governance.xml'
    if verify_signed(keystore / 'enclaves' / 'governance.p7s', ca) != gov.read_bytes():
        raise SecurityError(f'{gov.with_suffix(".p7s")} does not sign {gov}')
    checked = []
    for key in sorted((keystore / 'enclaves').glob('**/key.pem')):
        enclave_dir = key.parent
        enclave = '/' + enclave_dir.relative_to(keystore / 'enclaves').as_posix()
        perms = enclave_dir / 'permissions.xml'
        if verify_signed(enclave_dir / 'permissions.p7s', ca) != perms.read_bytes():
            raise SecurityError(f'{perms.with_suffix(".p7s")} does not sign {perms}')
        _openssl('verify', '-CAfile', str(enclave_dir / 'identity_ca.cert.pem'),
                 str(enclave_dir / 'cert.pem'))
        subject = _openssl('x509', '-in', str(enclave_dir / 'cert.pem'), '-noout',
                           '-subject', '-nameopt', 'RFC2253').decode().strip()
        if subject != f'subject=CN={enclave}':
            raise SecurityError(f'{enclave_dir / "cert.pem"}: {subject}, expected CN={enclave}')
        checked.append(enclave)
    return checked


def main(argv: list[str] | None = None) -> int:
    """Create or verify a keystore with an enclave for every enclave of the policy."""
    parser = argparse.ArgumentParser(prog='python3 -m soft_ilc_ros.security',
                                     description=__doc__.split('\n\n')[0])
    sub = parser.add_subparsers(dest='verb', required=True)
    create = sub.add_parser('create', help='keystore + one enclave per policy enclave')
    create.add_argument('keystore', type=Path)
    create.add_argument('--policy', type=Path, default=None,
                        help='sros2 policy XML (default: config/security/policy.xml)')
    create.add_argument('--domain-id', type=int,
                        default=int(os.environ.get('ROS_DOMAIN_ID', '0') or 0))
    verify = sub.add_parser('verify', help='check every signature of a keystore')
    verify.add_argument('keystore', type=Path)
    args = parser.parse_args(argv)
    try:
        if args.verb == 'create':
            policy = args.policy or default_policy()
            create_keystore(args.keystore, args.domain_id)
            for enclave in policy_enclaves(policy):
                print(create_enclave(args.keystore, enclave, policy, args.domain_id))
        else:
            for enclave in verify_keystore(args.keystore):
                print(f'{enclave}: OK')
    except (SecurityError, OSError, ET.ParseError) as exc:
        print(f'soft_ilc_ros.security: {exc}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
