# Local stand-in for the public eclipse-mosquitto:2, for machines that reach no image registry.
# ROOTFS is a `debootstrap --variant=minbase bookworm` root filesystem with Debian's mosquitto 2, imported by
# scripts/build-images. Laid out as the official image is: /mosquitto/{config,data,log} owned by the mosquitto
# user, the upstream example mosquitto.conf as the default config (so, as there, without a mounted config the
# broker listens on loopback only), the same entrypoint, ports and volumes, and the same CMD.
ARG ROOTFS
FROM ${ROOTFS}
LABEL org.quadftc.standin="eclipse-mosquitto:2" \
      org.quadftc.standin.source="debootstrap --variant=minbase bookworm + mosquitto"
COPY docker-entrypoint.sh /docker-entrypoint.sh
EXPOSE 1883
VOLUME ["/mosquitto/data", "/mosquitto/log"]
ENTRYPOINT ["/docker-entrypoint.sh"]
CMD ["/usr/sbin/mosquitto", "-c", "/mosquitto/config/mosquitto.conf"]
