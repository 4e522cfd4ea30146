# One image for every quadftc service: the plant (sitl_plant), the companion (companion) and the ground
# runner (quadftc). Build from the repository root:
#   docker build -f docker/Dockerfile -t quadftc:local .          # any Docker host with PyPI access
#   scripts/build-images                                         # offline: wheels from docker/wheelhouse only
# pip looks in docker/wheelhouse first (empty in a checkout; scripts/build-images fills it in its own build
# context) and, unless PIP_NO_INDEX=1, falls back to the package index for anything not there.
FROM python:3.11-slim AS build
LABEL org.quadftc.image="quadftc-build"
ARG PIP_NO_INDEX=0
COPY docker/wheelhouse/ /tmp/wheelhouse/
COPY pyproject.toml README* /tmp/src/
# Dependencies first, from pyproject.toml alone (no packages yet), so this layer is rebuilt only when they
# change; then the project itself. A venv in its own stage: the final image gets no wheels.
# [plot] brings matplotlib: the image is also the ground runner, which writes each flight's plots; [campaign]
# dask distributed and pyarrow: it is also a campaign's scheduler and workers.
RUN python -m venv /opt/quadftc/venv \
    && /opt/quadftc/venv/bin/pip install --no-cache-dir --disable-pip-version-check \
        --find-links /tmp/wheelhouse "/tmp/src[plot,campaign]"
COPY quadrotor/ /tmp/src/quadrotor/
COPY mavframe/ /tmp/src/mavframe/
COPY sitl_plant/ /tmp/src/sitl_plant/
COPY quadlaws/ /tmp/src/quadlaws/
COPY companion/ /tmp/src/companion/
COPY quadftc/ /tmp/src/quadftc/
RUN /opt/quadftc/venv/bin/pip install --no-cache-dir --disable-pip-version-check --no-deps \
        --find-links /tmp/wheelhouse --force-reinstall /tmp/src

FROM python:3.11-slim
LABEL org.quadftc.image="quadftc"
ARG UID=1000
ENV PATH=/opt/quadftc/venv/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    MAVLINK20=1 \
    QUADFTC_HOME=/opt/quadftc \
    MPLBACKEND=Agg \
    MPLCONFIGDIR=/var/cache/quadftc/matplotlib \
    NUMBA_CACHE_DIR=/var/cache/quadftc/numba
COPY --from=build /opt/quadftc/venv /opt/quadftc/venv
COPY configs/ /opt/quadftc/configs/
COPY missions/ /opt/quadftc/missions/

# A non-root user. /flights is where the ground runner writes (a named volume takes its owner and mode); it
# and the caches are writable by any uid too, so `user: <your uid>` works with a bind-mounted host folder.
RUN useradd --uid "$UID" --create-home --shell /usr/sbin/nologin quadftc \
    && mkdir -p /flights "$MPLCONFIGDIR" "$NUMBA_CACHE_DIR" \
    && chown -R quadftc:quadftc /flights /var/cache/quadftc \
    && chmod 1777 /flights "$MPLCONFIGDIR" "$NUMBA_CACHE_DIR"
USER quadftc
WORKDIR /flights
# Compile the numba kernels once, here, into NUMBA_CACHE_DIR: otherwise every container compiles them at start
# (about 15 s of CPU each; plant and companion starting together on two cores take twice that). The sweep
# compiles the batch kernel of each built-in law: what a campaign worker (the compose `campaign` profile) flies.
# The cache stays writable by any uid: numba refuses to decorate a function whose cache folder it cannot write.
RUN quadftc simulate --duration 2 --no-plots --out /tmp/warm-up >/dev/null \
    && quadftc sweep --controller cismc,pid,aftc --duration 0.5 --resolution 0.5 --no-progress --json \
        --out /tmp/warm-up/sweep >/dev/null \
    && rm -rf /tmp/warm-up && chmod -R a+rwX "$NUMBA_CACHE_DIR" "$MPLCONFIGDIR"

# 14540: plant -> companion (offboard link), 14550: plant -> ground station. UDP, as in PX4 SITL.
EXPOSE 14540/udp 14550/udp
CMD ["quadftc", "--help"]
