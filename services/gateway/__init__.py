"""The HTTP gateway (FastAPI on uvicorn) in front of the PSOM server, over Zenoh only.

Build it with :func:`sensorimotor_services.gateway.app.create_app`; run it with
``sensorimotor serve gateway`` or ``sensorimotor up``.
"""
