# Local stand-in for the public python:3.11-slim, for machines that reach no image registry.
# ROOTFS is a `debootstrap --variant=minbase bookworm` root filesystem with Debian's python3.11, venv and pip,
# imported by scripts/build-images. What the official image gives a Dockerfile is kept: python/python3/pip on
# PATH, pip that installs system-wide as root, LANG, PYTHON_VERSION and CMD ["python3"].
ARG ROOTFS
FROM ${ROOTFS}
LABEL org.quadftc.standin="python:3.11-slim" \
      org.quadftc.standin.source="debootstrap --variant=minbase bookworm + python3.11 python3-venv python3-pip"
ENV PATH=/usr/local/bin:/usr/local/sbin:/usr/sbin:/usr/bin:/sbin:/bin \
    LANG=C.UTF-8 \
    PYTHON_VERSION=3.11
CMD ["python3"]
