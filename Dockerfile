# One image for every flatnav service (docker-compose.yml runs each as its own container):
# `python -m services.node NAME`, the standalone router by default. Nothing is fetched at run time.
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /app

# services/scenarios.py looks for scenarios/ beside the source tree (SCENARIO_DIR is
# <services package>/../scenarios). A regular `pip install .` puts the packages in
# site-packages, where there is no scenarios/ ("unknown scenario 'paper'"), so the tree
# stays in /app and is installed in editable mode: /app/flatnav and /app/scenarios are
# found from any working directory, and the `flatnav` command works too.
COPY pyproject.toml README.md ./
COPY flatnav/ flatnav/
COPY services/ services/
COPY flatnav_app/ flatnav_app/
COPY scenarios/ scenarios/
RUN pip install --no-cache-dir -e . \
 && python -m compileall -q flatnav services \
 && useradd --create-home --uid 10001 flatnav \
 && mkdir /data && chown flatnav:flatnav /data

# /data: where the recorder writes; a named volume mounted there starts with this owner
USER flatnav
EXPOSE 7447
CMD ["python", "-m", "services.router"]
