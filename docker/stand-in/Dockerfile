# The stand-in for python:3.11-slim-bookworm that make-base.sh builds on a debootstrapped bookworm (ROOTFS):
# Debian's python3 as a virtual environment in /usr/local, where the official image has its python and pip, and
# pip configured like the host's (pip.conf, and the CA bundle it names; both made by make-base.sh).
ARG ROOTFS
FROM ${ROOTFS}
COPY pip.conf /etc/pip.conf
COPY ca-bundle.crt /etc/ssl/certs/pip-ca-bundle.crt
RUN python3 -m venv /usr/local && /usr/local/bin/pip --version
ENV LANG=C.UTF-8 PIP_DISABLE_PIP_VERSION_CHECK=1
CMD ["python3"]
