# One image for every flatnav service (docker-compose.yml runs each as its own container):
# `python -m services.node NAME`, the standalone router by default. Nothing is fetched at run time.
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src

# A regular install: the scenarios and the manifest are package data, so nothing is read from
# the source tree, which goes once installed
COPY pyproject.toml README.md ./
COPY flatnav/ flatnav/
COPY services/ services/
COPY flatnav_app/ flatnav_app/
RUN pip install --no-cache-dir . \
 && python -m services.compose_secrets folders /secrets \
 && rm -rf /src \
 && useradd --create-home --uid 10001 flatnav \
 && mkdir /data && chown -R flatnav:flatnav /data /secrets
# python -m imports from the working directory first: one without sources
WORKDIR /app

# /data: where the recorder writes; /secrets/*: the credentials' folders (the router makes
# them on the first start, services/compose_secrets.py); a named volume mounted on one
# starts with this owner
USER flatnav
EXPOSE 7447
CMD ["python", "-m", "services.router"]
